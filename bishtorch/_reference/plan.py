"""Slow, obvious twins of the planning kernels (plain Python loops; tiny inputs only).

- :func:`distance_field_naive` -- :meth:`bishtorch.plan.collision.DistanceField.from_mask` (brute force)
- :func:`field_query_naive` -- :meth:`~bishtorch.plan.collision.DistanceField.query` (trilinear, outside rule)
- :func:`field_lower_bound_naive` -- :meth:`~bishtorch.plan.collision.DistanceField.lower_bound`
- :func:`in_collision_naive` -- :meth:`bishtorch.plan.collision.CollisionModel.in_collision`, with the field's
  lower bound (same rule) or with brute-force distances to the obstacle voxel centres (``exact=True``)
"""

import itertools
import math

import torch
from torch import Tensor


def _centre(lo, res, ijk):
    return [lo[a] + (ijk[a] + 0.5) * res for a in range(3)]


def distance_field_naive(mask: Tensor, lo, res: float, empty_distance: float = 10.0) -> Tensor:
    """``[X, Y, Z]`` float64: per voxel centre, the smallest distance to an obstacle voxel centre."""
    X, Y, Z = mask.shape
    obst = [_centre(lo, res, ijk) for ijk in itertools.product(range(X), range(Y), range(Z)) if bool(mask[ijk])]
    out = torch.full((X, Y, Z), float(empty_distance), dtype=torch.float64)
    if not obst:
        return out
    for ijk in itertools.product(range(X), range(Y), range(Z)):
        c = _centre(lo, res, ijk)
        out[ijk] = min(math.dist(c, o) for o in obst)
    return out


def _cell(dist: Tensor, lo, res: float, p):
    """Clamped continuous index, lower corner, fraction and outside distance of one point."""
    n = dist.shape
    u = [(p[a] - lo[a]) / res - 0.5 for a in range(3)]
    uc = [min(max(u[a], 0.0), n[a] - 1) for a in range(3)]
    d_out = math.sqrt(sum(((u[a] - uc[a]) * res) ** 2 for a in range(3)))
    i0 = [min(math.floor(uc[a]), max(n[a] - 2, 0)) for a in range(3)]
    f = [uc[a] - i0[a] for a in range(3)]
    return i0, f, d_out


def _corner(dist, i0, bits):
    n = dist.shape
    return float(dist[tuple(min(i0[a] + bits[a], n[a] - 1) for a in range(3))])


def field_query_naive(dist: Tensor, lo, res: float, points: Tensor) -> Tensor:
    """``[P, 3]`` -> ``[P]`` float64 trilinear value; outside the box ``sqrt(d_out^2 + value(clamped)^2)``."""
    out = []
    for p in points.tolist():
        i0, f, d_out = _cell(dist, lo, res, p)
        v = 0.0
        for bits in itertools.product((0, 1), repeat=3):
            w = math.prod(f[a] if bits[a] else 1 - f[a] for a in range(3))
            v += w * _corner(dist, i0, bits)
        out.append(math.sqrt(d_out ** 2 + v ** 2) if d_out > 0 else v)
    return torch.tensor(out, dtype=torch.float64)


def field_lower_bound_naive(dist: Tensor, lo, res: float, points: Tensor) -> Tensor:
    """``[P, 3]`` -> ``[P]`` float64: ``max(0, max_corners(D_i - |p_c - x_i|))``, combined with ``d_out``."""
    out = []
    for p in points.tolist():
        i0, f, d_out = _cell(dist, lo, res, p)
        lb = 0.0
        for bits in itertools.product((0, 1), repeat=3):
            gap = res * math.sqrt(sum((f[a] - bits[a]) ** 2 for a in range(3)))
            lb = max(lb, _corner(dist, i0, bits) - gap)
        out.append(math.sqrt(d_out ** 2 + lb ** 2) if d_out > 0 else lb)
    return torch.tensor(out, dtype=torch.float64)


def in_collision_naive(model, q: Tensor, exact: bool = False, mask: Tensor | None = None) -> Tensor:
    """Loop twin of ``CollisionModel.in_collision`` for ``q [N, 6]`` -> ``[N]`` bool.

    Sphere centres come from ``Robot.forward`` (the dict FK, not the tensor one), one sphere at a time.
    ``exact=True`` replaces the field by brute-force distances to the centres of ``mask``'s obstacle voxels.
    """
    robot, field = model.robot, model.field
    lo, res = field.lo.tolist(), field.resolution
    obst = []
    if exact:
        X, Y, Z = mask.shape
        obst = [_centre(lo, res, ijk) for ijk in itertools.product(range(X), range(Y), range(Z)) if bool(mask[ijk])]
    pairs = model._pairs.T.tolist() if model.cfg.self_collision else []
    out = []
    for qi in q.tolist():
        fk = robot.forward(torch.tensor([qi], dtype=robot.dtype, device=robot.device), opening=model.cfg.opening)
        centres = []
        for link, c in zip(model.links, model.centers.tolist(), strict=True):
            T = fk[link][0].tolist()
            centres.append([sum(T[i][j] * c[j] for j in range(3)) + T[i][3] for i in range(3)])
        hit = False
        for c, r in zip(centres, model.radii.tolist(), strict=True):
            if exact:
                d = min((math.dist(c, o) for o in obst), default=float("inf"))
            else:
                d = float(field_lower_bound_naive(field.dist.cpu(), lo, res, torch.tensor([c]))[0])
            hit |= d - r - model.voxel_radius < 0
        for a, b in pairs:
            ra, rb = float(model.radii[a]), float(model.radii[b])
            hit |= math.dist(centres[a], centres[b]) - ra - rb < 0
        out.append(hit)
    return torch.tensor(out, dtype=torch.bool)
