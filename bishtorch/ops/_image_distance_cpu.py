"""Numba CPU kernels of :mod:`bishtorch.ops.image_distance` (``backend="numba"``).

:func:`line_features`, :func:`run_counts`, :func:`run_lookups`: :func:`~bishtorch.ops.image_distance.
prepare_slabs` of the non-empty lines (row features, range-maximum tables, run look-ups) in one pass per line
instead of the torch path's dozens of small tensor ops.

:func:`run_costs`: the row-pair costs of the run-based method (:func:`bishtorch.ops.hausdorff.
pairwise_directed_runs` both ways and their maximum) as plain loops, without the torch path's bucketing,
padded look-ups and transposed maximum.

:func:`slab_dp_lines`: the torch path scatters the costs of the non-empty lines into a full ``[T*Kt, M*Kd]``
matrix, lays it out ``[Kt, Kd, T, M]`` and runs :func:`bishtorch.ops.slab_dp.slab_dp` over every cell of every
pair. This kernel reads each pair's costs straight from the compact matrix and fills only its valid ``m x n``
block (the cells outside it never reach ``T[m-1, n-1]``).

Both give the torch path's integers.
"""

import numpy as np
from numba import njit

from bishtorch.ops.hausdorff import BIG
from bishtorch.ops.slab_dp import INF_COST

__all__ = ["line_features", "run_costs", "run_counts", "run_lookups", "slab_dp_lines"]


@njit(cache=True, nogil=True)
def run_costs(table_t, idx_t, row_t, table_b, idx_b, row_b, out):
    """``out[a, b] = max(h_ab, h_ba)``: row distances between the non-empty test and bank lines.

    Args:
        table_t, table_b: ``[2*L*W, Vt]``, ``[2*L*W, Vb]`` int16 range-maximum tables (line axis last).
        idx_t, row_t: ``[Qt]`` int64 run look-ups of the test lines into a table and their line (non-decreasing).
        idx_b, row_b: ``[Qb]`` the same for the bank lines.
        out: ``[Vt, Vb]`` int16 result.
    """
    Vt, Vb = out.shape
    out[:] = -1
    for q in range(idx_t.shape[0]):             # test runs in the bank tables: whole rows of out
        a, r = row_t[q], idx_t[q]
        for b in range(Vb):
            out[a, b] = max(out[a, b], table_b[r, b])
    buf = np.empty(Vt, np.int16)
    q, Qb = 0, idx_b.shape[0]
    while q < Qb:                               # bank runs in the test tables: one column of out per bank line
        b = row_b[q]
        buf[:] = -1
        while q < Qb and row_b[q] == b:
            r = idx_b[q]
            for a in range(Vt):
                buf[a] = max(buf[a], table_t[r, a])
            q += 1
        for a in range(Vt):
            out[a, b] = max(out[a, b], buf[a])


@njit(cache=True, nogil=True)
def slab_dp_lines(d, line_t, line_b, m, n, clean, out):
    """``out[t, s]`` = slab DP cost of test image ``t`` against bank image ``s`` (one direction).

    Args:
        d: ``[Vt, Vb]`` integer row distances between the non-empty test and bank lines.
        line_t: ``[T, Kt]`` int64 row of ``d`` of each test slab's line, ``-1`` for an empty line (cost ``BIG``).
        line_b: ``[M, Kd]`` int64 column of ``d`` of each bank slab's line, ``-1`` likewise.
        m, n: ``[T]``, ``[M]`` int64 valid slab counts.
        clean: ``mode == "clean"`` (else fidelity; the zero-slab and ``m < n`` rules of ``slab_dp``).
        out: ``[T, M]`` int64 result.
    """
    T, Kt = line_t.shape
    M, Kd = line_b.shape
    prev = np.empty(Kd, np.int64)
    row = np.empty(Kd, np.int64)
    for t in range(T):
        mt = m[t]
        for s in range(M):
            ns = n[s]
            if mt == 0 and (ns == 0 or not clean):
                out[t, s] = 0
                continue
            if ns == 0 or mt == 0 or (clean and mt < ns):
                out[t, s] = INF_COST
                continue
            for i in range(mt):
                a = line_t[t, i]
                for j in range(ns if i > 0 else 1):
                    b = line_b[s, j]
                    c = np.int64(BIG) if a < 0 or b < 0 else np.int64(d[a, b])
                    if i == 0:
                        row[0] = c                           # T[0, 0] = C[0, 0]
                    elif j == 0:
                        row[0] = prev[0] + c                 # first column: cumulative
                    elif j < i:
                        row[j] = c + min(prev[j], prev[j - 1])
                    else:
                        row[j] = c + prev[j - 1]             # forced diagonal
                if i == 0:
                    row[1:ns] = 0                            # T[0, j>0] = 0
                prev, row = row, prev
            out[t, s] = prev[ns - 1]


@njit(cache=True, nogil=True)
def _transform(mask, out):
    """``out[x]`` = distance to the nearest True of ``mask [W]`` (``BIG`` if none), as ``distance_transform_1d``."""
    W = mask.shape[0]
    last = -1
    for x in range(W):                          # nearest on the left (or at x)
        if mask[x]:
            last = x
        out[x] = x - last if last >= 0 else BIG
    last = -1
    for x in range(W - 1, -1, -1):              # nearest on the right
        if mask[x]:
            last = x
        if last >= 0:
            out[x] = min(out[x], last - x)


@njit(cache=True, nogil=True)
def line_features(lines, fg, bg, dt_fg, dt_bg, table):
    """Row features and range-maximum tables of ``lines [V, W]`` (``row_features``, ``range_max_table``).

    Args:
        lines: ``[V, W]`` bool lines.
        fg, bg: ``[V, W]`` bool results: foreground (border columns cleared), background class.
        dt_fg, dt_bg: ``[V, W]`` int16 results: their distance transforms.
        table: ``[2, L, W, V]`` int16 result (``L`` levels; the columns past a level's last start copy the level
            below, as in the torch code).
    """
    V, W = lines.shape
    L = table.shape[1]
    for v in range(V):
        first, last = W, -1
        for x in range(W):
            f = lines[v, x] and 0 < x < W - 1
            fg[v, x] = f
            if f:
                first = min(first, x)
                last = x
        for x in range(W):
            bg[v, x] = not fg[v, x] and first - 1 <= x <= last + 1 and last >= 0
        _transform(fg[v], dt_fg[v])
        _transform(bg[v], dt_bg[v])
    for c, dt in enumerate((dt_fg, dt_bg)):
        for x in range(W):
            for v in range(V):
                table[c, 0, x, v] = dt[v, x]
        for k in range(1, L):
            h = 1 << (k - 1)
            for x in range(W):
                for v in range(V):
                    a = table[c, k - 1, x, v]
                    table[c, k, x, v] = max(a, table[c, k - 1, x + h, v]) if x < W - h else a


@njit(cache=True, nogil=True)
def _line_runs(fg, bg, v, L, idx, write):
    """The run look-ups of line ``v`` (``run_queries``, unsorted), written to ``idx`` if ``write``; returns their
    number. Only a power-of-two run gives two equal look-ups (the torch code drops the copy)."""
    W = fg.shape[1]
    q = 0
    for c in range(2):
        mask = fg if c == 0 else bg
        x = 0
        while x < W:
            if not mask[v, x]:
                x += 1
                continue
            s = x
            while x < W and mask[v, x]:
                x += 1
            n = x - s                           # run [s, x - 1]
            k = 0
            while (2 << k) <= n:
                k += 1
            base = (c * L + k) * W
            if write:
                idx[q] = base + s
            q += 1
            if n != 1 << k:
                if write:
                    idx[q] = base + x - (1 << k)
                q += 1
    return q


@njit(cache=True, nogil=True)
def run_counts(fg, bg, L, counts):
    """``counts[v]`` = number of run look-ups of line ``v`` (``[V]`` int64 result)."""
    empty = np.empty(0, np.int64)
    for v in range(fg.shape[0]):
        counts[v] = _line_runs(fg, bg, v, L, empty, False)


@njit(cache=True, nogil=True)
def run_lookups(fg, bg, L, offsets, idx, row):
    """Run look-ups of every line, sorted within a line (``run_queries``' order).

    Args:
        fg, bg: ``[V, W]`` bool features.
        L: table levels.
        offsets: ``[V + 1]`` int64 first look-up of each line (cumulated :func:`run_counts`).
        idx, row: ``[Q]`` int64 results.
    """
    for v in range(fg.shape[0]):
        a, b = offsets[v], offsets[v + 1]
        _line_runs(fg, bg, v, L, idx[a:b], True)
        idx[a:b] = np.sort(idx[a:b])
        row[a:b] = v
