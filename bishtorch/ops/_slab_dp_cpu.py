"""Numba CPU kernel of :func:`bishtorch.ops.slab_dp.slab_dp_backtrack_batch` (``backend="numba"``).

Each DP's table over its valid ``m x n`` block (the only cells the walk reads) and its walk, as plain loops: the
pair lists of the torch code, which steps all walks together in ``Kt`` tensor steps.
"""

import numpy as np
from numba import njit

__all__ = ["backtrack_batch"]


@njit(cache=True, nogil=True)
def backtrack_batch(C, m, n, out):
    """Back-tracked pairs of ``B`` slab DPs (the released code's order, :func:`~bishtorch.ops.slab_dp.
    slab_dp_backtrack`).

    Args:
        C: ``[B, Kt, Kd]`` integer slab costs.
        m, n: ``[B]`` int64 valid slab counts.
        out: ``[B, Kt + 1, 2]`` int64, preset ``-1``; receives the pairs.

    Returns:
        the longest list's length (0 when every list is empty).
    """
    B, Kt, Kd = C.shape
    T = np.empty((Kt, Kd), np.int64)
    longest = 0
    for b in range(B):
        mb, nb = m[b], n[b]
        if mb <= 0 or nb <= 0:
            continue
        T[0, 0] = C[b, 0, 0]
        T[0, 1:nb] = 0
        for i in range(1, mb):
            T[i, 0] = T[i - 1, 0] + C[b, i, 0]
            for j in range(1, nb):
                T[i, j] = C[b, i, j] + (min(T[i - 1, j], T[i - 1, j - 1]) if j < i else T[i - 1, j - 1])
        i, j = mb - 1, nb - 1
        out[b, 0, 0], out[b, 0, 1] = i, j
        p = 1
        while i > 0:
            stay = j == 0 or (j < i and T[i - 1, j] <= T[i - 1, j - 1])   # ties keep the bank slab
            i, j = i - 1, j if stay else j - 1
            if i or j:                                                  # a final (0, 0) is appended below
                out[b, p, 0], out[b, p, 1] = i, j
                p += 1
        out[b, p, 0], out[b, p, 1] = 0, 0
        longest = max(longest, p + 1)
    return longest
