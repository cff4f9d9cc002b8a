"""Depth-noise model: off switch, axial std vs the model at 1 m and 2 m, quantisation, dropouts."""

import math

import numpy as np
import pytest
import torch

from bishtorch._reference.noise import depth_edge_mask_naive
from bishtorch.scene.depth import render_depth
from bishtorch.scene.noise import NoiseCfg, apply_noise, axial_sigma, depth_edge_mask, incidence_angle, quantize_depth
from bishtorch.scene.tabletop import Scene, SceneCfg, SceneObject, box_mesh
from bishtorch.sensor.camera import CameraCfg, look_at
from bishtorch.structures import LabeledMesh

# Astra-S focal length and baseline on a 320 x 240 crop (fast); range widened so 2 m + noise is kept.
CAM = CameraCfg(width=320, height=240, fx=570.3, fy=570.3, cx=160.0, cy=120.0, max_range=3.0)
QUIET = NoiseCfg(lateral=False, axial=False, quantize=False, grazing_deg=90.0, edge_dropout=0.0)


def _wall_scene(box=False):
    """A large wall in the plane x = 0 (normal +x); optionally a 0.2 m cube in front of it."""
    wv, wf = box_mesh((-0.01, 0.0, 0.0), (0.02, 20.0, 20.0))
    objs = []
    if box:
        v, f = box_mesh((0.5, 0.0, 0.0), (0.2, 0.2, 0.2))
        objs = [SceneObject(1, LabeledMesh("box", "box", v, f, np.zeros(len(f), np.int64), ("box",)),
                            np.eye(4), 0.15, np.zeros(2))]
    return Scene(SceneCfg(table_center=(0.0, 0.0, 0.0)), wv, wf, objs)


def _facing(dist, tilt_deg=0.0):
    """Camera at ``dist`` from the wall, its axis at ``tilt_deg`` from the wall normal, aimed at the origin."""
    t = math.radians(tilt_deg)
    eye = torch.tensor([[dist * math.cos(t), dist * math.sin(t), 0.0]], dtype=torch.float64)
    return look_at(eye, torch.zeros(1, 3, dtype=torch.float64))[0]


@pytest.fixture(scope="module")
def wall():
    scene = _wall_scene()
    return {d: render_depth(scene, CAM, _facing(d)) for d in (1.0, 2.0)}


def test_off_is_identity(wall):
    f = wall[1.0]
    g = apply_noise(f, CAM, NoiseCfg(enabled=False), seed=3)
    for name in ("depth", "object_id", "part_label", "normal"):
        assert torch.equal(getattr(f, name), getattr(g, name))
    q = apply_noise(f, CAM, QUIET, seed=3)
    assert torch.equal(q.depth, f.depth)


@pytest.mark.parametrize("dist", [1.0, 2.0])
def test_axial_std_matches_model(wall, dist):
    f = wall[dist]
    cfg = NoiseCfg(quantize=False, grazing_deg=90.0, edge_dropout=0.0)  # lateral on: a fronto-parallel wall
    g = apply_noise(f, CAM, cfg, seed=0)                                 # has constant z, so it adds nothing
    theta = incidence_angle(f, CAM)
    sigma = axial_sigma(f.depth, theta, cfg)
    assert float(sigma.mean()) == pytest.approx(0.0012 + 0.0019 * (dist - 0.4) ** 2, rel=1e-6)
    r = ((g.depth - f.depth) / sigma).flatten()
    assert float(r.mean()) == pytest.approx(0.0, abs=0.02)
    assert float(r.std()) == pytest.approx(1.0, abs=0.02)  # 76800 samples: std error ~0.003
    # Quantisation is applied to the noisy depth (same random stream), and adds at most ~dz^2 / 12.
    h = apply_noise(f, CAM, NoiseCfg(grazing_deg=90.0, edge_dropout=0.0), seed=0)
    torch.testing.assert_close(h.depth, quantize_depth(g.depth, CAM.fx, CAM.baseline, 0.125))
    dz = dist ** 2 * 0.125 / (CAM.fx * CAM.baseline)  # 2.9 mm at 1 m, 11.7 mm at 2 m
    s_model = math.sqrt(float((sigma ** 2).mean()))
    assert 0.9 * s_model < float((h.depth - f.depth).std()) < 1.1 * math.sqrt(s_model ** 2 + dz ** 2 / 12)


def test_quantisation_steps(wall):
    cfg = NoiseCfg(lateral=False, grazing_deg=90.0, edge_dropout=0.0, disparity_step=0.25)
    g = apply_noise(wall[1.0], CAM, cfg, seed=1)
    d = CAM.fx * CAM.baseline / g.depth[g.depth > 0].double() / 0.25
    torch.testing.assert_close(d, d.round(), atol=1e-3, rtol=0)
    levels = torch.unique(g.depth[g.depth > 0]).double().sort().values
    gaps = levels[1:] - levels[:-1]
    assert float(gaps.min()) > 0.9 * (0.99 ** 2 * 0.25 / (CAM.fx * CAM.baseline))


def test_grazing_dropout():
    scene = _wall_scene()
    cfg = NoiseCfg(lateral=False, axial=False, quantize=False, edge_dropout=0.0, grazing_deg=78.0)
    steep = render_depth(scene, CAM, _facing(1.0, tilt_deg=80.0))
    theta = incidence_angle(steep, CAM)
    g = apply_noise(steep, CAM, cfg)
    hit = steep.depth > 0
    assert bool((g.depth[hit & (theta > math.radians(78.5))] == 0).all())
    assert bool((g.depth[hit & (theta < math.radians(77.5))] > 0).all())
    assert bool((g.object_id[g.depth == 0] == -1).all())
    mild = render_depth(scene, CAM, _facing(1.0, tilt_deg=30.0))
    assert torch.equal(apply_noise(mild, CAM, cfg).depth, mild.depth)


def test_edge_dropout():
    f = render_depth(_wall_scene(box=True), CAM, _facing(1.2))
    cfg = NoiseCfg(lateral=False, axial=False, quantize=False, grazing_deg=90.0, edge_dropout=1.0)
    g = apply_noise(f, CAM, cfg, seed=0)
    on_box = f.object_id == 1
    # Box silhouette: a box pixel with a wall neighbour (0.4 m jump) is dropped, interior kept.
    pad = torch.nn.functional.pad(on_box[None, None].float(), (1, 1, 1, 1), value=1.0)
    interior = torch.nn.functional.max_pool2d(1 - pad, 3, 1)[0, 0] == 0
    border = on_box & ~interior
    assert int(border.sum()) > 50
    assert bool((g.depth[border] == 0).all())
    assert bool((g.depth[on_box & interior] > 0).all())
    p = apply_noise(f, CAM, NoiseCfg(lateral=False, axial=False, quantize=False, grazing_deg=90.0,
                                     edge_dropout=0.5), seed=0)
    assert 0.3 < float((p.depth[border] == 0).float().mean()) < 0.7


def test_edge_mask_matches_naive():
    g = torch.Generator().manual_seed(0)
    for radius, holes, rel in [(1, True, 0.0), (1, False, 0.05), (2, True, 0.02)]:
        d = 0.5 + (torch.rand(9, 11, generator=g) > 0.6).float() * 0.3 + torch.rand(9, 11, generator=g) * 0.01
        d[torch.rand(9, 11, generator=g) < 0.1] = 0
        fast = depth_edge_mask(d, 0.02, rel, radius, holes)
        assert torch.equal(fast, depth_edge_mask_naive(d, 0.02, rel, radius, holes))
        assert torch.equal(depth_edge_mask(d[None].expand(2, 9, 11), 0.02, rel, radius, holes)[1], fast)


def test_seeded(wall):
    a = apply_noise(wall[1.0], CAM, NoiseCfg(), seed=7)
    b = apply_noise(wall[1.0], CAM, NoiseCfg(), seed=7)
    c = apply_noise(wall[1.0], CAM, NoiseCfg(), seed=8)
    assert torch.equal(a.depth, b.depth) and not torch.equal(a.depth, c.depth)
