"""Canonical orientation: invariant to rotations of the input, right-handed, centroid fixed, labels untouched."""

import pytest
import torch

from bishtorch.data.orient import canonical_frame, canonical_rotation
from bishtorch.structures import SurfelCloud


def _cloud(g):
    # an asymmetric blob: distinct variances and skewness along every axis
    p = torch.randn(2000, 3, generator=g, dtype=torch.float64) * torch.tensor([3.0, 1.5, 0.5], dtype=torch.float64)
    p = p + 0.4 * p.abs() ** 1.5 * torch.tensor([1.0, -1.0, 0.0], dtype=torch.float64)
    n = torch.nn.functional.normalize(torch.randn(2000, 3, generator=g, dtype=torch.float64), dim=1)
    return SurfelCloud("blob", "cat", p, n, torch.full((2000,), 0.01, dtype=torch.float64),
                       torch.randint(0, 3, (2000,), generator=g))


def test_rotation_is_proper_and_invariant():
    g = torch.Generator().manual_seed(0)
    c = _cloud(g)
    R = canonical_rotation(c.points)
    assert torch.allclose(R @ R.T, torch.eye(3, dtype=R.dtype), atol=1e-12)
    assert torch.det(R) > 0
    out = canonical_frame(c)
    assert torch.equal(out.labels, c.labels) and torch.equal(out.radii, c.radii)
    assert torch.allclose(out.points.mean(0), c.points.mean(0), atol=1e-9)
    var = out.points.var(0)
    assert var[0] > var[1] > var[2]
    for _ in range(3):
        Q, _ = torch.linalg.qr(torch.randn(3, 3, generator=g, dtype=torch.float64))
        Q = Q * torch.det(Q)                                     # a proper rotation
        m = c.points.mean(0)
        turned = SurfelCloud(c.name, c.category, (c.points - m) @ Q.T + m, c.normals @ Q.T, c.radii, c.labels)
        again = canonical_frame(turned)
        assert torch.allclose(again.points, out.points, atol=1e-8)
        assert torch.allclose(again.normals, out.normals, atol=1e-8)


def test_yaw_cloud_turns_about_the_vertical_through_the_box_centre():
    from bishtorch.data.orient import yaw_cloud

    g = torch.Generator().manual_seed(1)
    c = _cloud(g)
    assert yaw_cloud(c, 0.0) is c
    q = yaw_cloud(c, 90.0)
    centre = (c.points.amin(0) + c.points.amax(0)) / 2
    d = c.points - centre
    want = torch.stack([-d[:, 1], d[:, 0], d[:, 2]], 1) + centre          # (x, y) -> (-y, x), z kept
    assert torch.allclose(q.points, want, atol=1e-9)
    assert torch.allclose(q.normals, torch.stack([-c.normals[:, 1], c.normals[:, 0], c.normals[:, 2]], 1), atol=1e-12)
    assert torch.equal(q.labels, c.labels) and torch.equal(q.radii, c.radii) and q.name == c.name
    back = c
    for _ in range(8):                                                      # eight 45-degree turns: a full circle
        back = yaw_cloud(back, 45.0)
    assert torch.allclose(back.points, c.points, atol=1e-9)
    with pytest.raises(ValueError, match="finite"):
        yaw_cloud(c, float("nan"))
