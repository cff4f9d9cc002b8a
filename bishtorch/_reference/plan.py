"""Slow, obvious twins of the planning kernels (plain Python loops; tiny inputs only).

- :func:`distance_field_naive` -- :meth:`bishtorch.plan.collision.DistanceField.from_mask` (brute force)
- :func:`field_query_naive` -- :meth:`~bishtorch.plan.collision.DistanceField.query` (trilinear, outside rule)
- :func:`field_lower_bound_naive` -- :meth:`~bishtorch.plan.collision.DistanceField.lower_bound`
- :func:`in_collision_naive` -- :meth:`bishtorch.plan.collision.CollisionModel.in_collision`, with the field's
  lower bound (same rule) or with brute-force distances to the obstacle voxel centres (``exact=True``)
- :func:`plane_clearance_naive` -- :meth:`~bishtorch.plan.collision.CollisionModel.plane_clearance` (cell corners
  and sampled rims); :func:`primitive_lowest_naive` -- the lowest point of each URDF primitive itself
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
        if model.plane is not None:
            hit |= min(plane_clearance_naive(model, qi, rim=360)) < 0
        out.append(hit)
    return torch.tensor(out, dtype=torch.bool)


def _primitive_points(p, rim: int) -> list[list[float]]:
    """Points of a URDF primitive (link frame) whose lowest one along any direction is the primitive's: the 8
    corners of a box, ``rim`` points on each end circle of a cylinder; a sphere gives its centre (radius apart)."""
    if p.kind == "box":
        loc = [[sx * p.size[0] / 2, sy * p.size[1] / 2, sz * p.size[2] / 2]
               for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    elif p.kind == "cylinder":
        r, L = p.size
        loc = [[r * math.cos(2 * math.pi * k / rim), r * math.sin(2 * math.pi * k / rim), e * L / 2]
               for k in range(rim) for e in (-1, 1)]
    else:
        loc = [[0.0, 0.0, 0.0]]
    P = p.pose.tolist()
    return [[sum(P[i][j] * v[j] for j in range(3)) + P[i][3] for i in range(3)] for v in loc]


def plane_clearance_naive(model, q: list[float], rim: int = 3600) -> list[float]:
    """Loop twin of ``CollisionModel.plane_clearance`` at one configuration ``q [6]`` -> ``K`` clearances: each
    sphere's cell (box cell: its 8 corners; cylinder slice: ``rim`` points on each end circle, error
    ``r (1 - cos(pi / rim))``; sphere: centre height - radius) at its lowest point above the plane, then, with
    ``plane_xy``, the larger of that and the centre's x-y distance to the rectangle minus the sphere radius."""
    robot = model.robot
    n, d = [float(v) for v in model.plane[:3]], float(model.plane[3])
    fk = robot.forward(torch.tensor([q], dtype=robot.dtype, device=robot.device), opening=model.cfg.opening)
    rect = None if model.plane_xy is None else [v.tolist() for v in model.plane_xy]
    out = []
    for k, link in enumerate(model.links):
        T = fk[link][0].tolist()
        R = [[T[i][j] for j in range(3)] for i in range(3)]
        c = [sum(R[i][j] * float(model.centers[k, j]) for j in range(3)) + T[i][3] for i in range(3)]
        A = model.cell_axes[k].tolist()
        ax = [[sum(R[i][j] * A[j][m] for j in range(3)) for i in range(3)] for m in range(3)]  # cell axes, base
        h = model.cell_half[k].tolist()
        disk, ball = float(model.cell_disk[k]), float(model.cell_ball[k])
        if disk > 0:
            pts = [[c[i] + e * h[2] * ax[2][i] + disk * (math.cos(t) * ax[0][i] + math.sin(t) * ax[1][i])
                    for i in range(3)] for e in (-1, 1) for t in (2 * math.pi * j / rim for j in range(rim))]
        else:
            pts = [[c[i] + sum(sg[m] * h[m] * ax[m][i] for m in range(3)) for i in range(3)]
                   for sg in itertools.product((-1, 1), repeat=3)]
        clear = min(sum(n[i] * x[i] for i in range(3)) + d for x in pts) - ball
        if rect is not None:
            gap = math.hypot(*(max(rect[0][a] - c[a], c[a] - rect[1][a], 0.0) for a in range(2)))
            clear = max(clear, gap - float(model.radii[k]))
        out.append(clear)
    return out


def primitive_lowest_naive(robot, q: list[float], plane: list[float], opening: float, rim: int = 3600
                           ) -> list[float]:
    """Per URDF collision primitive of ``robot`` at ``q [6]``: the height of its lowest point above ``plane``
    (``a x + b y + c z + d``, unit normal), from the primitive itself (box corners, sampled cylinder rims, sphere
    centre - radius), independent of the sphere cells."""
    from bishtorch.plan.collision import collision_primitives

    fk = robot.forward(torch.tensor([q], dtype=robot.dtype, device=robot.device), opening=opening)
    out = []
    for p in collision_primitives(robot.urdf_text):
        T = fk[p.link][0].tolist()
        pts = [[sum(T[a][b] * x[b] for b in range(3)) + T[a][3] for a in range(3)] for x in _primitive_points(p, rim)]
        ball = p.size[0] if p.kind == "sphere" else 0.0
        out.append(min(sum(plane[a] * x[a] for a in range(3)) + plane[3] for x in pts) - ball)
    return out
