"""Occupancy grid: free in front of a wall, occupied at it, unknown behind; clamping; loop twin; errors."""

import math

import pytest
import torch

from bishtorch._reference.scene import occupancy_naive
from bishtorch.perception.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyCfg, OccupancyGrid, build_occupancy, logit
from bishtorch.scene.depth import render_depth
from bishtorch.scene.tabletop import Scene, SceneCfg, box_mesh
from bishtorch.sensor.camera import CameraCfg, look_at
from tests.scene.boxes import CAM, box_scene, ring_poses

MID = CameraCfg(width=48, height=36, fx=40.0, fy=40.0, cx=24.0, cy=18.0, min_range=0.3, max_range=2.0)
SMALL = CameraCfg(width=12, height=9, fx=10.0, fy=10.0, cx=6.0, cy=4.5, min_range=0.3, max_range=2.0)
WALL_CFG = OccupancyCfg(lo=(-0.2, -0.3, 0.2), hi=(1.4, 0.3, 0.8))


def _wall_frame(cam=CAM):
    """A wall whose front face is at x = 1.01 (mid-voxel), seen head-on from (0, 0, 0.5)."""
    tv, tf = box_mesh((1.03, 0.0, 0.5), (0.04, 3.0, 3.0))
    scene = Scene(SceneCfg(table_center=(1.03, 0.0, 0.5)), tv, tf, [])
    eye = torch.tensor([[0.0, 0.0, 0.5]], dtype=torch.float64)
    pose = look_at(eye, torch.tensor([[1.0, 0.0, 0.5]], dtype=torch.float64))[0]
    return render_depth(scene, cam, pose)


def test_wall_free_occupied_unknown():
    f = _wall_frame()
    g = build_occupancy(f.depth, f.pose, CAM, WALL_CFG)
    assert g.logodds.shape == (80, 30, 30) and g.dtype == torch.float32
    q = torch.tensor([[0.6, 0.0, 0.5], [0.95, 0.05, 0.45], [1.01, 0.0, 0.5], [1.01, -0.1, 0.6],
                      [1.15, 0.0, 0.5], [1.3, 0.1, 0.4], [-0.1, 0.0, 0.5], [5.0, 0.0, 0.5]])
    want = [FREE, FREE, OCCUPIED, OCCUPIED, UNKNOWN, UNKNOWN, UNKNOWN, UNKNOWN]  # behind camera / outside box
    s = g.state(q)
    assert s.dtype == torch.int8 and s.tolist() == want
    # The whole visible wall face is occupied, and nothing in front of it is.
    st = g.states()
    wall_x = int((1.01 - WALL_CFG.lo[0]) / WALL_CFG.resolution)
    assert bool((st[wall_x] == OCCUPIED).all())
    assert not bool((st[:wall_x] == OCCUPIED).any()) and bool((st[wall_x + 1:] == UNKNOWN).all())
    # Cells in front of the wall and outside the view cone stay unknown.
    assert g.state(torch.tensor([[0.3, 0.28, 0.5]])).item() == UNKNOWN


def test_clamp_and_probability():
    f = _wall_frame(MID)
    g = OccupancyGrid(WALL_CFG)
    for _ in range(6):
        g.integrate(f.depth, f.pose, MID)
    lo = g.logodds
    st = g.states()
    assert math.isclose(float(lo[st == OCCUPIED].max()), logit(0.97), rel_tol=1e-6)
    assert math.isclose(float(lo[st == OCCUPIED].min()), logit(0.97), rel_tol=1e-6)
    assert math.isclose(float(lo[st == FREE].min()), logit(0.12), rel_tol=1e-6)
    p = g.probability()
    assert float(p[~g.observed].sub(0.5).abs().max()) == 0.0
    # A batch of frames equals frames inserted one by one.
    g6 = build_occupancy(f.depth.expand(6, -1, -1), f.pose.expand(6, -1, -1), MID, WALL_CFG)
    assert torch.equal(g6.logodds, g.logodds) and torch.equal(g6.observed, g.observed)


def test_tabletop_grid():
    scene = box_scene(((0.0, 0.0, 0.12, 0.08, 0.1),))
    f = render_depth(scene, CAM, ring_poses(3))
    cfg = OccupancyCfg(lo=(-0.3, -0.3, -0.06), hi=(0.3, 0.3, 0.3), ray_stride=2)
    g = build_occupancy(f.depth, f.pose, CAM, cfg)
    s = g.state(torch.tensor([[0.0, 0.0, 0.101], [0.2, 0.2, 0.011], [0.0, 0.0, 0.2], [0.0, 0.0, 0.05],
                              [0.25, 0.0, -0.05]]))
    # box top, table top, above the box, inside the box, under the table
    assert s.tolist() == [OCCUPIED, OCCUPIED, FREE, UNKNOWN, UNKNOWN]


@pytest.mark.parametrize("kw", [{}, {"ray_stride": 2, "clear_no_return": True}, {"step_fraction": 0.3}])
def test_matches_loop_twin(kw):
    scene = box_scene(((0.0, 0.0, 0.12, 0.08, 0.1),), table=(0.5, 0.5))
    poses = ring_poses(2, radius=0.7, elevation_deg=35.0, az0_deg=13.0, az1_deg=157.0)
    f = render_depth(scene, SMALL, poses)
    cfg = OccupancyCfg(lo=(-0.31, -0.29, -0.07), hi=(0.33, 0.3, 0.4), resolution=0.03, **kw)
    g = build_occupancy(f.depth.double(), f.pose, SMALL, cfg)
    assert g.dtype == torch.float64
    lo, obs = occupancy_naive(f.depth.double(), f.pose, SMALL, cfg)
    assert torch.equal(g.observed, obs) and int(obs.sum()) > 50
    torch.testing.assert_close(g.logodds, lo, atol=1e-12, rtol=0)


def test_device_and_dtype(device):
    f = _wall_frame()
    g = build_occupancy(f.depth.to(device), f.pose.to(device), CAM, WALL_CFG)
    assert g.logodds.device.type == device.type and g.dtype == torch.float32
    s = g.state(torch.tensor([[1.01, 0.0, 0.5]], dtype=torch.float64, device=device))
    assert s.device.type == device.type and s.item() == OCCUPIED


def test_bad_input():
    f = _wall_frame()
    with pytest.raises(ValueError, match="pose"):
        build_occupancy(f.depth, f.pose[:3], CAM, WALL_CFG)
    with pytest.raises(ValueError, match="camera"):
        build_occupancy(f.depth[:-1], f.pose, CAM, WALL_CFG)
    with pytest.raises(ValueError, match="F >= 1"):
        build_occupancy(f.depth[None][:0], f.pose[None][:0], CAM, WALL_CFG)
    with pytest.raises(ValueError, match="points"):
        OccupancyGrid(WALL_CFG).state(torch.zeros(4, 2))
    with pytest.raises(ValueError, match="empty workspace"):
        OccupancyCfg(lo=(0.0, 0.0, 0.0), hi=(1.0, 0.0, 1.0))
