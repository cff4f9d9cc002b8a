"""Slow, obvious twins of the scene-side kernels (plain Python loops; tiny inputs only).

- :func:`vote_labels_naive` -- :func:`bishtorch.perception.fusion.vote_labels`
- :func:`occupancy_naive` -- :meth:`bishtorch.perception.occupancy.OccupancyGrid.integrate` (+ states)
- :func:`euclidean_clusters_naive` -- :func:`bishtorch.perception.clusters.euclidean_clusters`
- :func:`viewpoint_filter_naive` -- :func:`bishtorch.perception.viewpoint_filter.viewpoint_filter`
- :func:`view_scores_naive` -- :func:`bishtorch.perception.next_view.view_scores`
"""

import math

import torch
from torch import Tensor


def vote_labels_naive(nbr_obj: Tensor, nbr_lab: Tensor, missing: Tensor) -> tuple[Tensor, Tensor]:
    """Loop twin of ``vote_labels``: most frequent pair among the non-missing neighbours, ties to the nearest."""
    out_o, out_l = [], []
    for o_row, l_row, m_row in zip(nbr_obj.tolist(), nbr_lab.tolist(), missing.tolist(), strict=True):
        votes = [(o, lb) for o, lb, m in zip(o_row, l_row, m_row, strict=True) if not m]
        if not votes:
            out_o.append(-1)
            out_l.append(-1)
            continue
        best = max(votes, key=lambda v: (votes.count(v), -votes.index(v)))
        out_o.append(best[0])
        out_l.append(best[1])
    return torch.tensor(out_o, dtype=torch.long), torch.tensor(out_l, dtype=torch.long)


def occupancy_naive(depth: Tensor, pose: Tensor, cam, cfg) -> tuple[Tensor, Tensor]:
    """Loop twin of the occupancy update (float64, per pixel and per sample).

    Args:
        depth: ``[F, H, W]``; pose: ``[F, 4, 4]``; cam: ``CameraCfg``; cfg: ``OccupancyCfg``.

    Returns:
        ``(logodds [X, Y, Z] float64, observed [X, Y, Z] bool)``.
    """
    X, Y, Z = cfg.shape
    res, lo = cfg.resolution, cfg.lo
    lg = lambda p: math.log(p / (1 - p))  # noqa: E731
    l_hit, l_miss, l_min, l_max = lg(cfg.p_hit), lg(cfg.p_miss), lg(cfg.p_min), lg(cfg.p_max)
    dmin = cam.min_range if cfg.depth_min is None else cfg.depth_min
    dmax = cam.max_range if cfg.depth_max is None else cfg.depth_max
    h = cfg.step_fraction * res
    logodds: dict[tuple, float] = {}

    def voxel(p):
        ijk = tuple(math.floor((p[a] - lo[a]) / res) for a in range(3))
        ok = all(0 <= ijk[a] < n for a, n in enumerate((X, Y, Z)))
        return ijk if ok else None

    for f in range(depth.shape[0]):
        T = pose[f].tolist()
        origin = [T[0][3], T[1][3], T[2][3]]
        free, occ = set(), set()
        for v in range(cam.height):
            for u in range(cam.width):
                d = float(depth[f, v, u])
                hit = dmin <= d <= dmax
                if hit:
                    d_ray = d
                elif d > dmax or (d <= 0 and cfg.clear_no_return):
                    d_ray = dmax
                else:
                    continue
                pc = [d_ray * ((u + 0.5 - cam.cx) / cam.fx), d_ray * ((v + 0.5 - cam.cy) / cam.fy), d_ray]
                end = [sum(T[a][b] * pc[b] for b in range(3)) + T[a][3] for a in range(3)]
                if hit and voxel(end) is not None:
                    occ.add(voxel(end))
                if u % cfg.ray_stride or v % cfg.ray_stride:
                    continue
                vec = [end[a] - origin[a] for a in range(3)]
                L = math.sqrt(sum(x * x for x in vec))
                k = 0
                o_v = [(origin[a] - lo[a]) / res for a in range(3)]
                u_v = [vec[a] / L / res for a in range(3)]
                while k * h < L:
                    ijk = tuple(math.floor(o_v[a] + u_v[a] * (k * h)) for a in range(3))
                    if all(0 <= ijk[a] < n for a, n in enumerate((X, Y, Z))):
                        free.add(ijk)
                    k += 1
        for c in free - occ:
            logodds[c] = min(max(logodds.get(c, 0.0) + l_miss, l_min), l_max)
        for c in occ:
            logodds[c] = min(max(logodds.get(c, 0.0) + l_hit, l_min), l_max)
    lo_t = torch.zeros(X, Y, Z, dtype=torch.float64)
    obs = torch.zeros(X, Y, Z, dtype=torch.bool)
    for c, val in logodds.items():
        lo_t[c] = val
        obs[c] = True
    return lo_t, obs


def euclidean_clusters_naive(points: Tensor, th_cl: float, min_size: int = 1, max_size: int | None = None) -> Tensor:
    """Breadth-first twin of ``euclidean_clusters`` (all-pairs distances; same numbering rule)."""
    pts = points.double().tolist()
    n = len(pts)
    comp = [-1] * n
    groups = []
    for s in range(n):
        if comp[s] >= 0:
            continue
        comp[s] = len(groups)
        queue, members = [s], [s]
        while queue:
            i = queue.pop()
            for j in range(n):
                if comp[j] < 0 and math.dist(pts[i], pts[j]) <= th_cl:
                    comp[j] = comp[s]
                    queue.append(j)
                    members.append(j)
        groups.append(sorted(members))
    ok = [g for g in groups if len(g) >= min_size and (max_size is None or len(g) <= max_size)]
    ok.sort(key=lambda g: (-len(g), g[0]))
    out = [-1] * n
    for c, g in enumerate(ok):
        for i in g:
            out[i] = c
    return torch.tensor(out, dtype=torch.long)


def viewpoint_filter_naive(cluster_points: Tensor, scan_poses: Tensor, map_points: Tensor | None,
                           map_radii: Tensor | None, cfg, rotations: Tensor) -> dict[str, Tensor]:
    """Loop twin of ``viewpoint_filter`` (conditions 1-4 per pair, occlusion per surfel).

    Args:
        cluster_points: ``[N, 3]``; scan_poses: ``[P, 4, 4]``; map_points / map_radii: ``[M, 3]`` / ``[M]`` or
            None; cfg: ``ViewFilterCfg``; rotations: ``[V, 3, 3]`` the views' camera-to-world rotations.

    Returns:
        dict of ``[V, P]`` bool ``fov``, ``direction``, ``in_range``, ``unoccluded``, ``compatible`` and ``[V]``
        ``accepted`` (before any fallback).
    """
    pts = cluster_points.double().tolist()
    lo = [min(p[a] for p in pts) for a in range(3)]
    hi = [max(p[a] for p in pts) for a in range(3)]
    c = [(lo[a] + hi[a]) / 2 for a in range(3)]
    rho_max = max(math.dist(p, c) for p in pts)
    R = rotations.double().tolist()
    V, P = len(R), scan_poses.shape[0]
    Tp = scan_poses.double().tolist()
    occ = [] if map_points is None else map_points.double().tolist()
    rad = [] if map_radii is None else map_radii.double().reshape(-1).expand(len(occ)).tolist()
    names = ("fov", "direction", "in_range", "unoccluded", "compatible")
    out = {k: torch.zeros(V, P, dtype=torch.bool) for k in names}
    dot = lambda a, b: sum(x * y for x, y in zip(a, b, strict=True))  # noqa: E731
    for k in range(V):
        z = [R[k][0][2], R[k][1][2], R[k][2][2]]
        oa = [c[a] - rho_max * z[a] for a in range(3)]
        for i in range(P):
            op = [Tp[i][a][3] for a in range(3)]
            zp = [Tp[i][a][2] for a in range(3)]
            zn = math.sqrt(dot(zp, zp))
            zp = [x / zn for x in zp]
            ray = [oa[a] - op[a] for a in range(3)]
            d = math.sqrt(dot(ray, ray))
            alpha = math.acos(max(-1.0, min(1.0, dot(ray, zp) / d)))
            beta = math.acos(max(-1.0, min(1.0, dot(ray, z) / d)))
            c1, c2, c3 = alpha < cfg.alpha_max, beta < cfg.beta_max, cfg.r_min < d < cfg.r_max
            c4 = True
            if cfg.occlusion and map_points is not None and (cfg.all_pairs or (c1 and c2 and c3)):
                t_max = max(0.0, 1.0 - cfg.end_margin / d)
                hits = 0
                for q, r in zip(occ, rad, strict=True):
                    rel = [q[a] - op[a] for a in range(3)]
                    t = dot(rel, ray) / (d * d)
                    perp = [rel[a] - t * ray[a] for a in range(3)]
                    if 0 <= t <= t_max and math.sqrt(dot(perp, perp)) < max(cfg.radius_scale * r, cfg.min_radius):
                        hits += 1
                c4 = hits < cfg.min_hits
            for name, val in zip(names, (c1, c2, c3, c4, c1 and c2 and c3 and c4), strict=True):
                out[name][k, i] = val
    out["accepted"] = out["compatible"].any(1)
    return out


def view_scores_naive(states: Tensor, lo, res: float, poses: Tensor, targets: Tensor, cam, decay: float,
                      step: float) -> list[float]:
    """Loop twin of ``view_scores``: per pose and target, project, walk the segment sample by sample."""
    n = states.shape
    out = []
    for T in poses.double().tolist():
        o = [T[0][3], T[1][3], T[2][3]]
        total = 0.0
        for t in targets.double().tolist():
            d = [t[a] - o[a] for a in range(3)]
            x, y, z = (sum(T[b][a] * d[b] for b in range(3)) for a in range(3))   # R^T d
            if not (cam.min_range <= z <= cam.max_range):
                continue
            u, v = cam.fx * x / z + cam.cx, cam.fy * y / z + cam.cy
            if not (0 <= u < cam.width and 0 <= v < cam.height):
                continue
            L = math.sqrt(sum(c * c for c in d))
            unknown, blocked, k = 0, False, 0
            while k * step < L - res:                       # up to one voxel before the target
                p = [o[a] + d[a] / L * k * step for a in range(3)]
                ijk = tuple(math.floor((p[a] - lo[a]) / res) for a in range(3))
                k += 1
                if not all(0 <= ijk[a] < n[a] for a in range(3)):
                    continue
                s = int(states[ijk])
                blocked |= s == 1
                unknown += s == -1
            if not blocked:
                total += decay ** unknown
        out.append(total)
    return out
