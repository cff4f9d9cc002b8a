"""Numba CPU kernel of :func:`bishtorch.ops.confidence.slab_cost_matrix` (``backend="numba"``).

Per view: the foreground ``F`` (border columns cleared), the background class ``B`` and both 1-D distance
transforms of every representative line (:mod:`bishtorch.ops.hausdorff`), then the bi-class distance
``max(h(F_a, F_b), h(F_b, F_a), h(B_a, B_b), h(B_b, B_a))`` of every (test slab, dataset slab) pair.
"""

import numpy as np
from numba import njit

__all__ = ["slab_costs"]

BIG = 32767  # bishtorch.ops.hausdorff.BIG


@njit(cache=True, nogil=True)
def _features(line, fg, bg, dt_fg, dt_bg):
    """Fill ``fg, bg [W]`` bool and ``dt_fg, dt_bg [W]`` int64 of one line; returns whether ``fg`` is empty."""
    W = line.shape[0]
    lo, hi = W, -1
    for x in range(W):
        fg[x] = line[x] and 0 < x < W - 1
        if fg[x]:
            lo, hi = min(lo, x), max(hi, x)
    for x in range(W):
        bg[x] = hi >= 0 and not fg[x] and lo - 1 <= x <= hi + 1
    for mask, dt in ((fg, dt_fg), (bg, dt_bg)):
        last = -1
        for x in range(W):  # distance to the nearest set column at or left of x, then right of x
            if mask[x]:
                last = x
            dt[x] = x - last if last >= 0 else BIG
        last = -1
        for x in range(W - 1, -1, -1):
            if mask[x]:
                last = x
            if last >= 0:
                dt[x] = min(dt[x], last - x)
    return hi < 0


@njit(cache=True, nogil=True)
def _directed(mask_a, dt_b):
    """``max_{x in A} DT_B(x)`` (``-1`` for an empty ``A``)."""
    d = -1
    for x in range(mask_a.shape[0]):
        if mask_a[x]:
            d = max(d, dt_b[x])
    return d


@njit(cache=True, nogil=True)
def slab_costs(test_line, data_line, out):
    """``out[v, a, b]`` = bi-class distance of test line ``a`` and dataset line ``b`` of view ``v``.

    Args:
        test_line: ``[V, Kt, W]`` bool; data_line: ``[V, Kd, W]`` bool.
        out: ``[V, Kt, Kd]`` int64: ``0`` where a line is empty, :data:`BIG` where a line has foreground on the
            border columns only.
    """
    V, Kt, W = test_line.shape
    Kd = data_line.shape[1]
    K = Kt + Kd
    fg = np.empty((K, W), np.bool_)
    bg = np.empty((K, W), np.bool_)
    dt_fg = np.empty((K, W), np.int64)
    dt_bg = np.empty((K, W), np.int64)
    empty = np.empty(K, np.bool_)
    raw = np.empty(K, np.bool_)
    for v in range(V):
        for k in range(K):
            line = test_line[v, k] if k < Kt else data_line[v, k - Kt]
            empty[k] = _features(line, fg[k], bg[k], dt_fg[k], dt_bg[k])
            raw[k] = line.any()
        for a in range(Kt):
            for b in range(Kt, K):
                if not (raw[a] and raw[b]):
                    out[v, a, b - Kt] = 0
                elif empty[a] or empty[b]:
                    out[v, a, b - Kt] = BIG
                else:
                    out[v, a, b - Kt] = max(max(_directed(fg[a], dt_fg[b]), _directed(fg[b], dt_fg[a])),
                                            max(_directed(bg[a], dt_bg[b]), _directed(bg[b], dt_bg[a])))
