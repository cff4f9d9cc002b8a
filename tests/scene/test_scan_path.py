"""Scan path: reachable within the joint limits, FK on the look-at goals, continuity, partial paths."""

from pathlib import Path

import pytest
import torch

from bishtorch.robot.kinematics import Robot
from bishtorch.scene.scan_path import ScanPathCfg, load_scan_cfg, make_scan_path, partial_path
from bishtorch.sensor.camera import CameraCfg, project, transform_points

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def robot():
    return Robot.load(dtype=torch.float64)


@pytest.fixture(scope="module")
def path(robot):
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # many small IK steps: one thread is faster on the shared CPU
    yield make_scan_path(load_scan_cfg(ROOT / "configs/scan/default.yaml"), robot)
    torch.set_num_threads(n)  # restored for the modules after this one


def test_yaml_is_default():
    assert load_scan_cfg(ROOT / "configs/scan/default.yaml") == ScanPathCfg()


def test_reachable_within_limits(path, robot):
    cfg = path.cfg
    assert len(path) == len(cfg.elevations_deg) * cfg.poses_per_arc
    assert bool(robot.within_limits(path.q).all())
    torch.testing.assert_close(robot.frame_pose(path.q, "camera_optical"), path.camera_poses)
    torch.testing.assert_close(path.camera_poses, path.goals, atol=1e-4, rtol=0)


def test_views_look_at_table_in_range(path):
    cam = CameraCfg()
    target = torch.tensor(path.cfg.target, dtype=torch.float64)
    local = transform_points(torch.linalg.inv(path.camera_poses), target.expand(len(path), 1, 3))[:, 0]
    uv, z = project(local, cam)
    assert bool(((z > 0.5) & (z < 2.0)).all())  # Table I sensor range
    torch.testing.assert_close(uv, torch.tensor([cam.cx, cam.cy], dtype=uv.dtype).expand_as(uv), atol=0.5, rtol=0)
    assert bool((path.camera_poses[:, 2, 3] > path.cfg.target[2] + 0.3).all())  # from above


def test_continuous(path):
    steps = (path.q[1:] - path.q[:-1]).abs().max(dim=1).values
    assert float(steps.max()) < 1.0  # rad: no IK-branch (wrist-flip) jumps between consecutive poses


def test_partial_paths(path):
    n = len(path)
    for frac, expect in [(0.25, n // 4), (0.5, n // 2), (0.75, 3 * n // 4), (1.0, n)]:
        p = partial_path(path, frac)
        assert len(p) == expect
        torch.testing.assert_close(p.q, path.q[:expect])
        torch.testing.assert_close(p.camera_poses, path.camera_poses[:expect])
    assert len(partial_path(path, 0.01)) == 1
    with pytest.raises(ValueError):
        partial_path(path, 0.0)
