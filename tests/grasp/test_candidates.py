"""GPD-style candidates: fast ops vs the loop twins, geometric sanity, bad input, hand configs."""

import math
from dataclasses import replace

import pytest
import torch
import yaml

from bishtorch._reference.grasp import gripper_collision_naive, local_frames_naive, search_hands_naive
from bishtorch.config.convert import build
from bishtorch.grasp import STAGES, CandidateCfg, GraspError, HandCfg, generate_grasps, plan_grasps_on_map
from bishtorch.grasp.candidates import (
    gripper_collision,
    hand_orientations,
    local_frames,
    sample_part_points,
    search_hands,
)
from bishtorch.grasp.hand import hand_to_gripper
from bishtorch.paths import REPO_ROOT
from bishtorch.robot.urdf import GripperCfg
from bishtorch.sensor.frames import SurfelMap
from bishtorch.testing.scenes.grasp import box, cylinder, merge, table

SMART_SIX = HandCfg.from_gripper(GripperCfg())


def small_scene(seed=0, n=260):
    """A cylinder handle (the part) beside a box, on a table: ``(points, normals, part_mask)``."""
    pts, nrm, src = merge(cylinder(n, 0.015, 0.08, (0.0, 0.0, 0.005), seed),
                          box(n, (0.05, 0.04, 0.06), (0.0, 0.07, 0.03), seed + 1),
                          table(n, 0.1, 0.0, seed=seed + 2))
    gen = torch.Generator().manual_seed(seed)
    nrm = torch.nn.functional.normalize(nrm + 0.05 * torch.randn(nrm.shape, generator=gen, dtype=nrm.dtype), dim=-1)
    return pts, nrm, src == 0


def corners(poses, lo, hi):
    """``[G, 8, 3]`` world corners of the hand-frame box ``[lo, hi]``."""
    lo, hi = torch.tensor(lo, dtype=poses.dtype), torch.tensor(hi, dtype=poses.dtype)
    sel = torch.tensor([[i >> k & 1 for k in range(3)] for i in range(8)], dtype=poses.dtype)
    c = lo + sel * (hi - lo)  # [8, 3]
    return c @ poses[:, :3, :3].transpose(1, 2) + poses[:, None, :3, 3]


def hand_boxes(hand):
    ha, w, hh = hand.aperture / 2, hand.finger_width, hand.hand_height / 2
    return [((0, ha, -hh), (hand.hand_depth, ha + w, hh)), ((0, -ha - w, -hh), (hand.hand_depth, -ha, hh)),
            ((-hand.palm_depth, -hand.palm_width / 2, -hand.palm_height / 2), (0, hand.palm_width / 2,
                                                                              hand.palm_height / 2))]


class TestHandCfg:
    def test_gpd_defaults(self):
        h = HandCfg()
        assert (h.finger_width, h.hand_outer_diameter, h.hand_depth, h.hand_height, h.init_bite) == (
            0.01, 0.12, 0.06, 0.02, 0.01)
        assert h.aperture == pytest.approx(0.10) and h.nn_radius == pytest.approx(0.11)

    @pytest.mark.parametrize("name, expected", [("gpd", HandCfg()), ("smart_six", SMART_SIX)])
    def test_yaml_configs(self, name, expected):
        cfg = build(HandCfg, yaml.safe_load((REPO_ROOT / "configs" / "hand" / f"{name}.yaml").read_text()))
        for k in vars(expected):
            assert getattr(cfg, k) == pytest.approx(getattr(expected, k)), k

    def test_exception(self):
        with pytest.raises(ValueError, match="outer_diameter"):
            HandCfg(hand_outer_diameter=0.02)

    def test_gripper_frame_matches_urdf_fingers(self):
        """An open finger of the robot's URDF sits where the hand frame puts the right finger."""
        g = GripperCfg()
        T = hand_to_gripper(SMART_SIX)  # hand <- gripper_base
        finger_hand = torch.tensor([SMART_SIX.hand_depth / 2, SMART_SIX.aperture / 2 + SMART_SIX.finger_width / 2,
                                    0.0, 1.0], dtype=torch.float64)
        in_base = torch.linalg.inv(T) @ finger_hand
        # URDF: finger_left joint at y = closed_gap / 2 + fy / 2 (+ stroke when open), box centre fz / 2 above bz.
        expected = [0.0, g.closed_gap / 2 + g.finger_size[1] / 2 + g.max_opening / 2,
                    g.body_size[2] + g.finger_size[2] / 2]
        assert torch.allclose(in_base[:3], torch.tensor(expected, dtype=torch.float64), atol=1e-12)
        assert torch.det(T[:3, :3]) == pytest.approx(1.0)


class TestLocalFrames:
    def test_matches_reference(self):
        pts, nrm, part = small_scene()
        s = sample_part_points(part, 6, seed=1)
        fast, ref = local_frames(pts, nrm, s, 0.01), local_frames_naive(pts, nrm, s, 0.01)
        assert torch.allclose(fast[..., 0], ref[..., 0], atol=1e-9)  # normal: sign fixed by the mean normal
        assert torch.allclose((fast[..., 2] * ref[..., 2]).sum(-1).abs(), torch.ones(6, dtype=torch.float64))
        assert torch.allclose(torch.det(fast), torch.ones(6, dtype=torch.float64))

    def test_cylinder_axes(self):
        pts, nrm = cylinder(2000, 0.02, 0.1)
        f = local_frames(pts, nrm, torch.arange(0, 2000, 200), 0.01)
        assert (f[..., 2, 2].abs() > 0.999).all()  # curvature axis = cylinder axis
        radial = torch.nn.functional.normalize(pts[::200, :2], dim=-1)
        assert ((f[:, :2, 0] * radial).sum(-1) > 0.99).all()  # normal = outward radial (up to the sampling)


class TestSearchHands:
    @pytest.mark.parametrize("cfg", [CandidateCfg(num_samples=5),
                                     CandidateCfg(num_samples=3, num_orientations=3, hand_axes=(0, 1, 2),
                                                  num_finger_placements=4, deepen=False),
                                     CandidateCfg(num_samples=3, num_finger_placements=3, deepen_step=0.007),
                                     CandidateCfg(num_samples=2, num_finger_placements=1)])
    @pytest.mark.parametrize("hand", [HandCfg(), SMART_SIX])
    def test_matches_reference(self, cfg, hand):
        pts, nrm, part = small_scene(seed=3)
        s = sample_part_points(part, cfg.num_samples, cfg.seed)
        rot = hand_orientations(local_frames(pts, nrm, s, cfg.nn_radius_frames), cfg.num_orientations, cfg.hand_axes)
        fast = search_hands(pts, part, s, rot, hand, replace(cfg, chunk_elements=5000))  # many chunks
        ref = search_hands_naive(pts, part, s, rot, hand, cfg)
        for k, v in ref.items():
            got = getattr(fast, k)
            if v.dtype == torch.float64:
                assert torch.allclose(got, v, atol=1e-12), k
            else:
                assert torch.equal(got, v), k
        # The comparison covers real placements (GPD's single placement puts the sample on the right finger's
        # inner face, so it rarely fits).
        assert fast.fingers_free.any() or cfg.num_finger_placements == 1

    def test_chunking_invariant(self):
        pts, nrm, part = small_scene(seed=4)
        a = generate_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=8), keep_invalid=True)
        b = generate_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=8, chunk_elements=3000), keep_invalid=True)
        assert torch.equal(a.stages, b.stages) and torch.equal(a.poses, b.poses) and torch.equal(a.width, b.width)


class TestGripperCollision:
    @pytest.mark.parametrize("margin", [0.0, 0.004])
    def test_matches_reference(self, margin):
        pts, nrm, part = small_scene(seed=5)
        gen = torch.Generator().manual_seed(0)
        R = torch.linalg.qr(torch.randn(40, 3, 3, generator=gen, dtype=torch.float64)).Q
        R = R * torch.det(R)[:, None, None]  # proper rotations
        o = pts[torch.randint(0, pts.shape[0], (40,), generator=gen)] + 0.03 * torch.randn(
            40, 3, generator=gen, dtype=torch.float64)
        fast = gripper_collision(R, o, pts, SMART_SIX, margin, chunk_elements=4000)
        ref = gripper_collision_naive(R, o, pts, SMART_SIX, margin)
        assert torch.equal(fast, ref)
        assert 0 < int(fast.sum()) < 40  # both outcomes occur


class TestGenerateGrasps:
    def test_cylinder_closing_perpendicular_to_axis(self):
        r = 0.015
        pts, nrm = cylinder(3000, r, 0.12)
        g = generate_grasps(pts, nrm, torch.ones(3000, dtype=torch.bool), cfg=CandidateCfg(num_samples=12))
        assert len(g) >= 12
        assert (g.closing[:, 2].abs() < 1e-6).all()  # closing direction perpendicular to the axis
        assert (g.width >= 2 * r - 1e-3).all()  # GPD width = extent of the points; sampling leaves < 1 mm
        assert (g.width <= HandCfg().aperture).all()

    def test_wide_box_not_grasped_across_wide_side(self):
        size = (0.2, 0.04, 0.16)  # x and z wider than the 0.10 m aperture, y thinner
        pts, nrm = box(6000, size, seed=2)
        g = generate_grasps(pts, nrm, torch.ones(6000, dtype=torch.bool), cfg=CandidateCfg(num_samples=40))
        assert (g.closing[:, 1].abs() > 0.999).any()  # across the thin side
        # Nothing closes along the wide side; what comes nearest are corner pinches at 22.5 deg (GPD allows them).
        assert (g.closing[:, 0].abs() < math.cos(math.radians(20))).all()
        assert (g.width <= HandCfg().aperture).all()

    @pytest.mark.parametrize("hand", [HandCfg(), SMART_SIX])
    def test_never_collides_with_table(self, hand):
        pc, nc = cylinder(2500, 0.02, 0.15, seed=1)
        pc = pc[:, [2, 0, 1]] + torch.tensor([-0.075, 0.0, 0.02], dtype=torch.float64)  # lying along x on the table
        nc = nc[:, [2, 0, 1]]
        pts, nrm, src = merge((pc, nc), table(12000, 0.25, 0.0, seed=2))
        cfg = CandidateCfg(num_samples=30)
        alone = generate_grasps(pc, nc, torch.ones(2500, dtype=torch.bool), hand, cfg)
        g = generate_grasps(pts, nrm, src == 0, hand, cfg)  # same samples: the part comes first
        assert 0 < len(g) < len(alone)  # the table removes grasps from below, keeps some
        zmin = torch.stack([corners(g.poses, lo, hi)[..., 2].min(-1).values for lo, hi in hand_boxes(hand)]).min(0)
        assert (zmin.values > -2e-3).all()  # no box reaches below the table (2 mm: point spacing)
        zmin_alone = torch.stack([corners(alone.poses, lo, hi)[..., 2].min(-1).values
                                  for lo, hi in hand_boxes(hand)]).min(0)
        assert (zmin_alone.values < -0.01).any()  # without the table some would go through it

    def test_stages_and_select(self):
        pts, nrm, part = small_scene(seed=6)
        g = generate_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=10), keep_invalid=True)
        assert g.stages.shape == (80, len(STAGES))
        assert (g.stages[:, 1:] <= g.stages[:, :-1]).all()  # cumulative
        assert list(g.stage_counts.values()) == g.stages.sum(0).tolist()
        v = generate_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=10))
        assert torch.equal(v.poses, g.poses[g.valid]) and v.stage_counts == g.stage_counts
        assert (v.num_part >= CandidateCfg().min_part_points).all() and (v.placement >= 0).all()
        R = v.poses[:, :3, :3]
        assert torch.allclose(R.transpose(1, 2) @ R, torch.eye(3, dtype=torch.float64).expand_as(R), atol=1e-12)
        assert part[v.sample_index].all()

    def test_seeded_and_dtype(self):
        pts, nrm, part = small_scene(seed=7)
        a = generate_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=6, seed=3))
        b = generate_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=6, seed=3))
        assert torch.equal(a.poses, b.poses)
        c = generate_grasps(pts.float(), nrm.float(), part, cfg=CandidateCfg(num_samples=6, seed=3))
        assert c.poses.dtype == c.width.dtype == torch.float32
        assert c.stage_counts["sampled"] == a.stage_counts["sampled"] == 48

    def test_device(self, device):
        pts, nrm, part = small_scene(seed=8)
        cpu = generate_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=6))
        dev = generate_grasps(pts.to(device), nrm.to(device), part.to(device), cfg=CandidateCfg(num_samples=6))
        assert dev.poses.device.type == device.type
        assert dev.stage_counts == cpu.stage_counts

    def test_exception_no_part_points(self):
        pts, nrm, part = small_scene()
        with pytest.raises(GraspError, match="no point of part handle"):
            generate_grasps(pts, nrm, torch.zeros_like(part), part_name="handle")
        surfels = SurfelMap(pts.float(), nrm.float(), torch.full((pts.shape[0],), 0.01), torch.ones(
            pts.shape[0], dtype=torch.long), torch.where(part, 1, 0))
        with pytest.raises(GraspError, match="no point of part 3"):
            plan_grasps_on_map(surfels, part=3)
        assert len(plan_grasps_on_map(surfels, part=1, object_id=1, cfg=CandidateCfg(num_samples=4)).scores) > 0

    def test_no_collision_free_candidate(self):
        pts, nrm, part = small_scene()
        g = generate_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=6, collision_margin=0.05))
        assert len(g) == 0 and g.poses.shape == (0, 4, 4) and g.width.shape == (0,)
        assert g.stage_counts["part_support"] > 0 and g.stage_counts["collision_free"] == 0

    def test_flat_part_has_no_finger_placement(self):
        pts, nrm = table(20000, 0.3)  # a dense plane fills both finger slabs of every orientation
        part = pts[:, :2].norm(dim=-1) < 0.05  # far from the plane's edges (which a hand could pinch)
        g = generate_grasps(pts, nrm, part, cfg=CandidateCfg(num_samples=8))
        assert len(g) == 0 and g.stage_counts["sampled"] == 64 and g.stage_counts["fingers_free"] == 0
