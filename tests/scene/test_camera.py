"""Camera model: field of view, projection / back-projection round trip, look-at, YAML."""

import math
from pathlib import Path

import pytest
import torch

from bishtorch.sensor.camera import (
    CameraCfg,
    backproject,
    load_camera_cfg,
    look_at,
    pixel_rays,
    project,
    transform_points,
)

ROOT = Path(__file__).resolve().parents[2]


def test_astra_yaml_and_fov():
    cam = load_camera_cfg(ROOT / "configs/camera/astra_s.yaml")
    assert cam == CameraCfg()
    assert (cam.width, cam.height) == (640, 480)
    assert cam.fov_x_deg == pytest.approx(58.6, abs=0.1)
    assert cam.fov_y_deg == pytest.approx(45.6, abs=0.1)
    c2 = CameraCfg.from_fov(640, 480, 60.0, 49.5)
    assert (c2.fov_x_deg, c2.fov_y_deg) == (pytest.approx(60.0), pytest.approx(49.5))


def test_pixel_rays_edges_match_fov():
    cam = CameraCfg(width=64, height=48, fx=50.0, fy=40.0, cx=32.0, cy=24.0)
    rays = pixel_rays(cam, torch.float64)
    assert rays.shape == (48, 64, 3) and bool((rays[..., 2] == 1).all())
    # Pixel centres: the outer edge of the last pixel is half a pixel beyond its centre.
    half_fov_x = math.atan(rays[0, -1, 0].item() + 0.5 / cam.fx)
    assert math.degrees(2 * half_fov_x) == pytest.approx(cam.fov_x_deg)


def test_round_trip(device):
    cam = CameraCfg(width=32, height=24, fx=30.0, fy=31.0, cx=16.5, cy=11.0)
    depth = (0.5 + torch.rand(2, 24, 32, dtype=torch.float64)).to(device)
    pts = backproject(depth, cam)
    assert pts.shape == (2, 24, 32, 3) and pts.device.type == device.type
    uv, z = project(pts, cam)
    torch.testing.assert_close(z, depth)
    u = torch.arange(32, dtype=torch.float64, device=device) + 0.5
    v = torch.arange(24, dtype=torch.float64, device=device) + 0.5
    torch.testing.assert_close(uv[..., 0], u.expand(2, 24, 32))
    torch.testing.assert_close(uv[..., 1], v[:, None].expand(2, 24, 32))


def test_look_at_optical_convention():
    eye = torch.tensor([[0.3, 0.2, 0.8], [1.0, -0.5, 0.6]], dtype=torch.float64)
    target = torch.tensor([0.9, 0.0, 0.05], dtype=torch.float64).expand(2, 3)
    T = look_at(eye, target)
    R = T[:, :3, :3]
    torch.testing.assert_close(R.transpose(1, 2) @ R, torch.eye(3, dtype=R.dtype).expand(2, 3, 3))
    assert torch.det(R).allclose(torch.ones(2, dtype=R.dtype))
    # The target lies on the optical axis, in front; image x is horizontal and y points downwards.
    local = transform_points(torch.linalg.inv(T), target[:, None, :])[:, 0]
    torch.testing.assert_close(local[:, :2], torch.zeros(2, 2, dtype=R.dtype), atol=1e-12, rtol=0)
    assert bool((local[:, 2] > 0).all())
    assert torch.allclose(R[:, 2, 0], torch.zeros(2, dtype=R.dtype), atol=1e-12)
    assert bool((R[:, 2, 1] < 0).all())
