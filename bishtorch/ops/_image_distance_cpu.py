"""Numba CPU kernels of :func:`bishtorch.ops.image_distance.image_distance` (``backend="numba"``).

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

__all__ = ["run_costs", "slab_dp_lines"]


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
