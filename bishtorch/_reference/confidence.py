"""Slow, obvious twin of :mod:`bishtorch.ops.confidence`: a literal port of ``getPointProbability`` as the golden
transfer README describes it (float32 scalars, ``std::round`` half away from zero, rows ``start - 1 .. end - 1``,
columns ``x - 1``; a row ``-1`` is dropped: our defined behaviour).
"""

import math

import numpy as np

from bishtorch._reference.hausdorff import row_distance_naive


def _round_half_away(x: np.float32) -> np.float32:
    return np.float32(math.copysign(math.floor(abs(float(x)) + 0.5), float(x)))


def penalty_map_naive(t_start, t_end, t_height, t_lines, d_lines, pairs, cost, size: int) -> np.ndarray:
    """Penalty map of one direction, lines given in the analysed (possibly rotated) image's coordinates.

    Args:
        t_start, t_end, t_height: the test slabs' rows (valid slabs only).
        t_lines, d_lines: ``[n, W]`` bool representative lines of the test / dataset slabs.
        pairs: list of ``(a, b)`` in the code's order.
        cost: DP cost of this direction.
        size: image size (square).
    """
    f = np.float32
    P = np.zeros((size, size), np.float32)
    Hn = f(len(d_lines)) * f(sum(int(h) for h in t_height))
    c = f(cost) / Hn
    for a, b in pairs:
        aline = [x for x in range(size) if t_lines[a][x]]
        dline = [x for x in range(size) if d_lines[b][x]]
        Cab = f(row_distance_naive(t_lines[a], d_lines[b]))
        ratio = f(len(dline)) / f(len(aline))
        for r in range(int(t_start[a]) - 1, int(t_end[a])):
            if r < 0:
                continue
            for x in aline:
                m = _round_half_away(f(dline[0]) + ratio * f(x - aline[0]))
                P[r, x - 1] = (c + Cab) + f(abs(f(x) - m))
    return P


def confidence_naive(th, tv, dh, dv, pairs_h, pairs_v, cost_h, cost_v, size: int = 256, sigma: float = 150.0):
    """``(P, w)`` for one view; slabs as dicts with ``start``, ``end``, ``height``, ``line`` (valid slabs only,
    v lines in our unflipped convention; they are flipped here into the code's rotated coordinates)."""
    Ph = penalty_map_naive(
        th["start"], th["end"], th["height"], th["line"], dh["line"], pairs_h, cost_h, size
    )
    Pv = penalty_map_naive(
        tv["start"],
        tv["end"],
        tv["height"],
        [ln[::-1] for ln in tv["line"]],
        [ln[::-1] for ln in dv["line"]],
        pairs_v,
        cost_v,
        size,
    )
    P = (Ph + Pv).astype(np.float32)
    w = np.exp(-(P * P) / np.float32(sigma) ** 2).astype(np.float32)
    return P, w
