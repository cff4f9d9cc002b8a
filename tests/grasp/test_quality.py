"""Analytic grasp quality: antipodality, force closure, centring, support, GPD's label, the scorer protocol."""

import math

import pytest
import torch

from bishtorch.grasp import (
    STAGES,
    AnalyticScorer,
    CandidateCfg,
    Grasps,
    GraspScorer,
    HandCfg,
    QualityCfg,
    generate_grasps,
    grasp_quality,
    plan_grasps,
)
from bishtorch.grasp.quality import closing_region
from bishtorch.testing.scenes.grasp import cylinder, merge, table

F64 = torch.float64


def identity_grasps(n: int = 1) -> Grasps:
    """``n`` grasps at the world origin with the hand frame = world frame (x approach, y closing)."""
    z = torch.zeros(n, dtype=torch.long)
    return Grasps(torch.eye(4, dtype=F64).expand(n, 4, 4).clone(), torch.zeros(n, dtype=F64),
                  torch.zeros(n, dtype=F64), z, z, z, z, z, torch.ones(n, len(STAGES), dtype=torch.bool))


def plates(normal_left, normal_right, gap=0.04, offset=0.0, n=100, seed=0):
    """Two patches facing the fingers at ``y = offset -+ gap / 2`` inside the closing region, given normals."""
    g = torch.Generator().manual_seed(seed)
    out = []
    for sign, nrm in ((-1, normal_left), (1, normal_right)):
        u = torch.rand(n, 2, generator=g, dtype=F64)
        p = torch.stack([0.01 + 0.04 * u[:, 0], torch.full((n,), offset + sign * gap / 2, dtype=F64),
                         (u[:, 1] - 0.5) * 0.018], -1)
        out.append((p, torch.nn.functional.normalize(torch.tensor(nrm, dtype=F64), dim=0).expand(n, 3)))
    pts, nrm, _ = merge(*out)
    return pts, nrm


class TestAntipodal:
    def test_opposite_beats_parallel(self):
        opp = grasp_quality(identity_grasps(), *plates((0, -1, 0), (0, 1, 0)))
        par = grasp_quality(identity_grasps(), *plates((0, 1, 0), (0, 1, 0)))
        assert opp.antipodal.item() == pytest.approx(1.0) and par.antipodal.item() == 0.0
        assert opp.force_closure.item() > 0 > par.force_closure.item()
        assert opp.score.item() > par.score.item()
        assert opp.full.item() and not par.full.item() and par.half.item()  # GPD label: FULL vs HALF

    def test_friction_cone(self):
        t = math.radians(15)
        pts, nrm = plates((0, -math.cos(t), math.sin(t)), (0, math.cos(t), math.sin(t)))  # 15 deg off the axis
        wide = grasp_quality(identity_grasps(), pts, nrm, cfg=QualityCfg(friction_coef=math.tan(math.radians(20))))
        narrow = grasp_quality(identity_grasps(), pts, nrm, cfg=QualityCfg(friction_coef=math.tan(math.radians(10))))
        assert wide.full.item() and wide.antipodal.item() > 0
        assert not narrow.half.item() and narrow.antipodal.item() == 0.0 and narrow.force_closure.item() < 0

    def test_force_closure_margin(self):
        """Nguyen: the margin is (theta - angle between normal and contact line) / theta."""
        t = math.radians(10)
        pts, nrm = plates((0, -math.cos(t), math.sin(t)), (0, math.cos(t), -math.sin(t)))
        q = grasp_quality(identity_grasps(), pts, nrm)
        theta = math.radians(20)
        assert q.force_closure.item() == pytest.approx((theta - t) / theta, abs=0.02)


class TestTerms:
    def test_centring(self):
        centred = grasp_quality(identity_grasps(), *plates((0, -1, 0), (0, 1, 0)))
        shifted = grasp_quality(identity_grasps(), *plates((0, -1, 0), (0, 1, 0), offset=0.025))
        assert centred.centring.item() > 0.95 and shifted.centring.item() == pytest.approx(0.5, abs=0.02)

    def test_centring_uses_the_part(self):
        pts, nrm = plates((0, -1, 0), (0, 1, 0))
        part = pts[:, 1] > 0  # only the right patch is the part
        q = grasp_quality(identity_grasps(), pts, nrm, part_mask=part)
        assert q.centring.item() == pytest.approx(1 - 0.02 / 0.05, abs=1e-9)

    def test_support(self):
        few = grasp_quality(identity_grasps(), *plates((0, -1, 0), (0, 1, 0), n=3))
        many = grasp_quality(identity_grasps(), *plates((0, -1, 0), (0, 1, 0), n=50))
        assert few.support.item() == pytest.approx(0.5) and many.support.item() == 1.0
        assert not few.full.item() and many.full.item()

    def test_empty_closing_region(self):
        pts, nrm = plates((0, -1, 0), (0, 1, 0))
        q = grasp_quality(identity_grasps(), pts + torch.tensor([1.0, 0, 0], dtype=F64), nrm)
        assert q.score.item() == pytest.approx(-0.3 / 1.0) and q.viable_left.item() == 0

    def test_batch_equals_loop(self):
        pts, nrm = cylinder(3000, 0.015, 0.12)
        g = generate_grasps(pts, nrm, torch.ones(3000, dtype=torch.bool), cfg=CandidateCfg(num_samples=6))
        batch = grasp_quality(g, pts, nrm)
        for i in range(0, len(g), 7):
            one = grasp_quality(g.select(torch.tensor([i])), pts, nrm)
            for a, b in zip(batch, one, strict=True):
                assert torch.allclose(a[i:i + 1].to(F64), b.to(F64)), i

    def test_closing_region_matches_search(self):
        """The closing region recomputed from the poses holds the points the candidate search counted."""
        pts, nrm, src = merge(cylinder(2000, 0.015, 0.12), table(3000, 0.12, seed=1))
        g = generate_grasps(pts, nrm, src == 0, cfg=CandidateCfg(num_samples=8))
        gi, _, _ = closing_region(g.poses, pts, HandCfg())
        assert torch.equal(torch.bincount(gi, minlength=len(g)), g.num_closing)


class TestScorer:
    def test_protocol_and_ranking(self):
        pts, nrm = cylinder(3000, 0.015, 0.12)
        part = torch.ones(3000, dtype=torch.bool)
        assert isinstance(AnalyticScorer(), GraspScorer)
        plan = plan_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=8))
        assert len(plan.grasps) > 0 and (plan.scores[:-1] >= plan.scores[1:]).all()
        best = grasp_quality(plan.grasps.select(torch.tensor([0])), pts, nrm)
        assert best.full.item() and best.force_closure.item() > 0  # a cylinder is grasped antipodally

        class Narrowest:  # a plug-in scorer: any callable with the protocol's signature
            def __call__(self, grasps, points, normals, part_mask=None):
                return -grasps.width

        plan2 = plan_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=8), scorer=Narrowest())
        assert (plan2.grasps.width[:-1] <= plan2.grasps.width[1:]).all()

    def test_wide_cylinder_has_no_force_closure(self):
        """A cylinder wider than the aperture only gets shallow bites (GPD keeps them); none is force closure."""
        pts, nrm = cylinder(3000, 0.08, 0.1)
        g = generate_grasps(pts, nrm, torch.ones(3000, dtype=torch.bool), cfg=CandidateCfg(num_samples=8))
        q = grasp_quality(g, pts, nrm)
        assert len(g) > 0 and (q.force_closure < 0).all() and not q.full.any()

    def test_exception(self):
        with pytest.raises(ValueError, match="friction_coef"):
            QualityCfg(friction_coef=0.0)
        with pytest.raises(ValueError, match="weights"):
            QualityCfg(w_antipodal=-1.0)
