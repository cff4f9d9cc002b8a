"""Slow, obvious twins of :mod:`bishtorch.grasp.candidates` (plain Python loops over hypotheses and points, in
Python floats; tiny inputs only). They follow GPD's C++ (``local_frame.cpp``, ``finger_hand.cpp``,
``hand_set.cpp``) step by step.

- :func:`local_frames_naive` -- :func:`bishtorch.grasp.candidates.local_frames`
- :func:`search_hands_naive` -- :func:`bishtorch.grasp.candidates.search_hands`
- :func:`gripper_collision_naive` -- :func:`bishtorch.grasp.candidates.gripper_collision`
"""

import math

import numpy as np
import torch
from torch import Tensor


def _sub(p, q):
    return [p[0] - q[0], p[1] - q[1], p[2] - q[2]]


def _to_frame(R, d):
    """``R^T d`` for a row-major 3x3 list ``R``."""
    return [sum(R[i][j] * d[i] for i in range(3)) for j in range(3)]


def local_frames_naive(points: Tensor, normals: Tensor, samples: Tensor, radius: float) -> Tensor:
    """Loop twin of ``local_frames``: ``[S, 3, 3]`` columns (normal, binormal, curvature axis), float64.

    Eigenvectors come from ``numpy.linalg.eigh``; their signs may differ from the fast op's (the curvature
    axis is defined up to sign).
    """
    P, Nn = points.tolist(), normals.tolist()
    out = []
    for s in samples.tolist():
        M = [[0.0] * 3 for _ in range(3)]
        avg = [0.0, 0.0, 0.0]
        for p, n in zip(P, Nn, strict=True):
            d = _sub(p, P[s])
            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= radius * radius:
                for i in range(3):
                    avg[i] += n[i]
                    for j in range(3):
                        M[i][j] += n[i] * n[j]
        _, vec = np.linalg.eigh(np.array(M))
        curv, normal = vec[:, 0], vec[:, 2]
        if float(np.dot(avg, normal)) < 0:
            normal = -normal
        out.append(np.stack([normal, np.cross(curv, normal), curv], axis=1))
    return torch.tensor(np.array(out), dtype=torch.float64).reshape(-1, 3, 3)


def search_hands_naive(points: Tensor, part_mask: Tensor, samples: Tensor, rotations: Tensor, hand, cfg) -> dict:
    """Loop twin of ``search_hands``: per (sample, orientation), GPD's ``HandSet::evalHands`` literally.

    Returns:
        ``{"bite", "placement", "width", "num_closing", "num_part", "palm_free", "fingers_free", "origins"}``
        as tensors with ``C = S * O`` rows.
    """
    P_all, part = points.tolist(), part_mask.tolist()
    S, O = rotations.shape[:2]
    R_all = rotations.tolist()
    P = cfg.num_finger_placements
    D, w, depth, h = hand.hand_outer_diameter, hand.finger_width, hand.hand_depth, hand.hand_height
    half = [i * (D - w) / (P - 1) if P > 1 else 0.0 for i in range(P)]
    a = [v - D + w for v in half] + half  # finger slab lower edges
    r_nn = max(D - w, depth, h / 2)
    res = {k: [] for k in ("bite", "placement", "width", "num_closing", "num_part", "palm_free", "fingers_free",
                           "origins")}

    def evaluate_fingers(pts, bite):
        """GPD ``FingerHand::evaluateFingers``: 2P booleans, all False on a palm collision or no point."""
        cropped = []
        for x, y, _ in pts:
            if x < bite:
                if x < bite - depth:
                    return [False] * (2 * P)
                cropped.append(y)
        if not cropped:
            return [False] * (2 * P)
        return [all(not (a[j] < y < a[j] + w) for y in cropped) for j in range(2 * P)]

    for si, s in enumerate(samples.tolist()):
        c = P_all[s]
        nbrs = [k for k, p in enumerate(P_all) if sum(v * v for v in _sub(p, c)) <= r_nn * r_nn]
        for o in range(O):
            R = R_all[si][o]
            loc = [(_to_frame(R, _sub(P_all[k], c)), part[k]) for k in nbrs]
            loc = [(q, pk) for q, pk in loc if abs(q[2]) < h / 2]  # crop by hand height
            pts = [q for q, _ in loc]
            fingers = evaluate_fingers(pts, hand.init_bite)
            palm_free = any(x < hand.init_bite for x, _, _ in pts) and all(
                x >= hand.init_bite - depth for x, _, _ in pts)
            valid = [i for i in range(P) if fingers[i] and fingers[P + i]]
            bite, idx = hand.init_bite, -1
            if valid:
                idx = valid[math.ceil(len(valid) / 2) - 1]
                if cfg.deepen:
                    k = 1
                    while hand.init_bite + k * cfg.deepen_step <= depth + 1e-9 * cfg.deepen_step:
                        b = hand.init_bite + k * cfg.deepen_step
                        f = evaluate_fingers(pts, b)
                        if not (f[idx] and f[P + idx]):
                            break
                        bite = b
                        k += 1
            n_close = n_part = 0
            ys = []
            centre = 0.0
            if idx >= 0:
                left, right = a[idx] + w, a[P + idx]
                centre = 0.5 * (left + right)
                for (x, y, _), pk in loc:
                    if bite - depth < x < bite and left < y < right:
                        n_close += 1
                        n_part += int(pk)
                        ys.append(y)
            o_loc = [bite - depth, centre, 0.0]
            res["origins"].append([c[i] + sum(R[i][j] * o_loc[j] for j in range(3)) for i in range(3)])
            res["bite"].append(bite)
            res["placement"].append(idx)
            res["width"].append(max(ys) - min(ys) if ys else 0.0)
            res["num_closing"].append(n_close)
            res["num_part"].append(n_part)
            res["palm_free"].append(palm_free)
            res["fingers_free"].append(bool(valid))
    out = {k: torch.tensor(v, dtype=torch.float64) for k, v in res.items() if k in ("bite", "width", "origins")}
    out.update({k: torch.tensor(res[k], dtype=torch.long) for k in ("placement", "num_closing", "num_part")})
    out.update({k: torch.tensor(res[k], dtype=torch.bool) for k in ("palm_free", "fingers_free")})
    return out


def gripper_collision_naive(rotations: Tensor, origins: Tensor, points: Tensor, hand, margin: float = 0.0) -> Tensor:
    """Loop twin of ``gripper_collision``: ``[G]`` bool, True when a point lies strictly inside a finger box or
    the palm box (inflated by ``margin``)."""
    out = []
    ha, m = hand.aperture / 2, margin
    for R, o in zip(rotations.tolist(), origins.tolist(), strict=True):
        hit = False
        for p in points.tolist():
            x, y, z = _to_frame(R, _sub(p, o))
            finger = (-m < x < hand.hand_depth + m and ha - m < abs(y) < ha + hand.finger_width + m
                      and abs(z) < hand.hand_height / 2 + m)
            palm = (hand.palm_depth > 0 and -hand.palm_depth - m < x < m and abs(y) < hand.palm_width / 2 + m
                    and abs(z) < hand.palm_height / 2 + m)
            if finger or palm:
                hit = True
                break
        out.append(hit)
    return torch.tensor(out, dtype=torch.bool)
