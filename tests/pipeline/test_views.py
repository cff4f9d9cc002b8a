"""Views: the released code's 5 x 8 grid, the Fibonacci alternative, poses and the cloud frame."""

import math

import numpy as np
import pytest
import torch

from bishtorch.pipeline.views import (
    ViewsCfg,
    camera_distance,
    camera_poses,
    cloud_frame,
    invert_rigid,
    view_angles,
    view_rotations,
)


def _check_rotations(R):
    eye = torch.eye(3, dtype=R.dtype).expand_as(R)
    torch.testing.assert_close(R @ R.transpose(1, 2), eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(R.shape[0], dtype=R.dtype), atol=1e-12, rtol=0)


def test_grid_order_and_formula():
    cfg = ViewsCfg()
    R = view_rotations(cfg)
    assert R.shape == (40, 3, 3)
    _check_rotations(R)
    ang = torch.rad2deg(view_angles(cfg))
    for iy, ty in enumerate([0, 45, 90, 135, 180]):
        for iz, tz in enumerate(range(0, 360, 45)):
            v = 8 * iy + iz  # theta_y outer, theta_z inner
            assert ang[v].tolist() == pytest.approx([ty, tz])
            a, b = math.radians(ty), math.radians(tz)
            rz = np.array([[math.cos(b), -math.sin(b), 0], [math.sin(b), math.cos(b), 0], [0, 0, 1]])
            ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
            np.testing.assert_allclose(R[v].numpy(), rz @ ry, atol=1e-12)


@pytest.mark.parametrize("name,step,count", [("grid24", 60, 24), ("grid40", 45, 40), ("grid60", 36, 60)])
def test_grid_configs_follow_one_rule(name, step, count):
    """The configs' grids: one angular step in elevation and azimuth, poles included (40 views at 45 degrees)."""
    import yaml

    from bishtorch.cli.hydra_compose import CONFIG_DIR

    raw = yaml.safe_load((CONFIG_DIR / "views" / f"{name}.yaml").read_text())
    cfg = ViewsCfg(kind=raw["kind"], **{k: tuple(raw[k]) for k in ("grid_theta_y_deg", "grid_theta_z_deg") if k in raw})
    ang = torch.rad2deg(view_angles(cfg))
    assert ang.shape == (count, 2)
    assert torch.unique(ang[:, 0]).tolist() == pytest.approx(list(range(0, 181, step)))
    assert torch.unique(ang[:, 1]).tolist() == pytest.approx(list(range(0, 360, step)))
    _check_rotations(view_rotations(cfg))


def test_grid_camera_positions():
    R = view_rotations(ViewsCfg())
    poses = camera_poses(R, torch.tensor([2.0], dtype=torch.float64))[0]  # [V, 4, 4]
    pos = poses[:, :3, 3]
    torch.testing.assert_close(pos[0], torch.tensor([0.0, 0.0, -2.0], dtype=torch.float64))
    equator = torch.tensor([-2.0, 0.0, 0.0], dtype=torch.float64)  # theta_y = 90, theta_z = 0
    torch.testing.assert_close(pos[16], equator, atol=1e-12, rtol=0)
    # the 8 pole views share the camera position (in-plane rotations only)
    torch.testing.assert_close(pos[:8], pos[:1].expand(8, 3))
    torch.testing.assert_close(pos[32:], pos[32:33].expand(8, 3))
    # every camera looks at the origin along its +z
    look = poses[:, :3, 2]
    torch.testing.assert_close(look, -pos / 2.0, atol=1e-12, rtol=0)
    # image rows (camera y) are horizontal in the world: perpendicular to the world z axis
    assert poses[:, 2, 1].abs().max() < 1e-12


@pytest.mark.parametrize("k", [24, 40, 60])
def test_fibonacci_views(k):
    cfg = ViewsCfg(kind="fibonacci", num_views=k)
    R = view_rotations(cfg)
    assert R.shape == (k, 3, 3)
    _check_rotations(R)
    d = R[:, :, 2]  # viewing directions
    assert d.mean(0).norm() < 0.05  # balanced on the sphere
    cos = d @ d.T - 2 * torch.eye(k, dtype=d.dtype)
    min_angle = torch.arccos(cos.max(1).values.clamp(-1, 1)).min()
    assert min_angle > 0.5 * math.sqrt(4 * math.pi / k)  # no two views nearly coincide
    assert R[:, 2, 1].abs().max() < 1e-12  # same in-plane convention as the grid


def test_views_cfg_errors():
    with pytest.raises(ValueError):
        view_rotations(ViewsCfg(kind="fibonacci"))
    with pytest.raises(ValueError):
        view_rotations(ViewsCfg(kind="grid", num_views=24))
    with pytest.raises(ValueError):
        view_rotations(ViewsCfg(kind="spiral", num_views=24))


def test_camera_poses_and_inverse(device):
    R = view_rotations(ViewsCfg()).float().to(device)
    rho = torch.tensor([0.3, 1.0], device=device)
    poses = camera_poses(R, rho)
    assert poses.shape == (2, 40, 4, 4) and poses.device.type == device.type
    torch.testing.assert_close(poses[..., :3, 3].norm(dim=-1), rho[:, None].expand(2, 40))
    inv = invert_rigid(poses)
    eye = torch.eye(4, device=device).expand(2, 40, 4, 4)
    torch.testing.assert_close(inv @ poses, eye, atol=1e-6, rtol=0)
    # world-to-camera of the origin is (0, 0, rho): straight ahead
    origin_cam = inv[..., :3, 3]
    torch.testing.assert_close(origin_cam[..., 2], rho[:, None].expand(2, 40))
    torch.testing.assert_close(origin_cam[..., :2], torch.zeros(2, 40, 2, device=device), atol=1e-6, rtol=0)


def test_cloud_frame_ignores_padding(device):
    pts = torch.zeros(3, 5, 3)
    pts[0, :4] = torch.tensor([[0.0, 0, 0], [1, 2, 3], [-1, 0, 1], [0.5, 1, 0]])
    pts[0, 4] = 100.0  # padding
    pts[1, :2] = torch.tensor([[2.0, 2, 2], [4, 2, 0]])
    pts = pts.to(device)
    lengths = torch.tensor([4, 2, 0], device=device)
    center, r_bb = cloud_frame(pts, lengths)
    torch.testing.assert_close(center.cpu(), torch.tensor([[0.0, 1, 1.5], [3, 2, 1], [0, 0, 0]]))
    torch.testing.assert_close(r_bb.cpu(), torch.tensor([math.sqrt(1 + 1 + 1.5**2), math.sqrt(2), 0.0]))


def test_camera_distance():
    assert camera_distance(1.0, 256.0, 256) == pytest.approx(1.1 / 0.45)
    r = torch.tensor([0.1, 0.2])
    torch.testing.assert_close(camera_distance(r, 512.0, 256), r * (2 * 1.1 / 0.45))
