"""Small synthetic clouds for the grasp tests and benchmark (float64, seeded, metres, z up)."""

import math

import torch
from torch import Tensor

F64 = torch.float64


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def cylinder(n: int, radius: float, height: float, centre=(0.0, 0.0, 0.0), seed: int = 0) -> tuple[Tensor, Tensor]:
    """Lateral surface of a z-aligned cylinder from ``centre`` up ``height``: ``(points, normals) [n, 3]``."""
    g = _gen(seed)
    th = torch.rand(n, generator=g, dtype=F64) * 2 * math.pi
    z = torch.rand(n, generator=g, dtype=F64) * height
    c = torch.tensor(centre, dtype=F64)
    nrm = torch.stack([th.cos(), th.sin(), torch.zeros_like(th)], -1)
    return radius * nrm + torch.stack([torch.zeros_like(z), torch.zeros_like(z), z], -1) + c, nrm


def box(n: int, size, centre=(0.0, 0.0, 0.0), seed: int = 0) -> tuple[Tensor, Tensor]:
    """Area-weighted random points on the six faces of an axis-aligned box: ``(points, normals) [n, 3]``."""
    g = _gen(seed)
    s = torch.tensor(size, dtype=F64)
    areas = torch.tensor([s[1] * s[2], s[0] * s[2], s[0] * s[1]], dtype=F64).repeat_interleave(2)
    face = torch.multinomial(areas / areas.sum(), n, replacement=True, generator=g)
    u = torch.rand(n, 3, generator=g, dtype=F64) - 0.5
    axis, sign = face // 2, (face % 2) * 2 - 1
    u[torch.arange(n), axis] = 0.5 * sign.to(F64)
    nrm = torch.zeros(n, 3, dtype=F64)
    nrm[torch.arange(n), axis] = sign.to(F64)
    return u * s + torch.tensor(centre, dtype=F64), nrm


def table(n: int, half: float, z: float = 0.0, centre=(0.0, 0.0), seed: int = 0) -> tuple[Tensor, Tensor]:
    """Random points of the square ``|x|, |y| < half`` at height ``z``, normal ``+z``."""
    g = _gen(seed)
    xy = (torch.rand(n, 2, generator=g, dtype=F64) * 2 - 1) * half + torch.tensor(centre, dtype=F64)
    pts = torch.cat([xy, torch.full((n, 1), z, dtype=F64)], 1)
    return pts, torch.tensor([0.0, 0.0, 1.0], dtype=F64).expand(n, 3).clone()


def handle_arc(n: int, major: float, minor: float, centre, seed: int = 0) -> tuple[Tensor, Tensor]:
    """Half torus in the x-z plane (a jug handle) bulging towards ``+x`` from ``centre``."""
    g = _gen(seed)
    u = (torch.rand(n, generator=g, dtype=F64) - 0.5) * math.pi  # along the arc
    v = torch.rand(n, generator=g, dtype=F64) * 2 * math.pi  # around the tube
    ring = torch.stack([u.cos(), torch.zeros_like(u), u.sin()], -1)  # arc direction from the centre
    nrm = v.cos()[:, None] * ring + v.sin()[:, None] * torch.tensor([0.0, 1.0, 0.0], dtype=F64)
    return torch.tensor(centre, dtype=F64) + major * ring + minor * nrm, nrm


def merge(*parts: tuple[Tensor, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
    """Concatenate clouds; returns ``(points, normals, source index [N])``."""
    pts = torch.cat([p for p, _ in parts])
    nrm = torch.cat([n for _, n in parts])
    src = torch.cat([torch.full((p.shape[0],), i, dtype=torch.long) for i, (p, _) in enumerate(parts)])
    return pts, nrm, src


def jug_scene(n_total: int = 30000, n_handle: int = 3000, seed: int = 0) -> tuple[Tensor, Tensor, Tensor]:
    """A jug (body cylinder + handle) beside two boxes on a table: ``(points, normals, handle mask)``.

    Counts: handle ``n_handle``, body 25 %, boxes 15 % each, table the rest of ``n_total``.
    """
    body_r, body_h = 0.06, 0.2
    n_body, n_box = n_total // 4, (n_total * 15) // 100
    n_table = n_total - n_handle - n_body - 2 * n_box
    pts, nrm, src = merge(
        handle_arc(n_handle, 0.05, 0.012, (body_r - 0.005, 0.0, 0.11), seed),
        cylinder(n_body, body_r, body_h, (0.0, 0.0, 0.0), seed + 1),
        box(n_box, (0.08, 0.15, 0.12), (-0.05, 0.22, 0.06), seed + 2),
        box(n_box, (0.06, 0.06, 0.18), (0.05, -0.2, 0.09), seed + 3),
        table(n_table, 0.4, 0.0, (0.0, 0.0), seed + 4),
    )
    return pts, nrm, src == 0
