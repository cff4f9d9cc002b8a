"""Numba CPU kernels of :mod:`bishtorch.ops.transfer` (``backend="numba"``).

The same labels as the torch implementation, as plain loops: the background search walks the candidate
table of one query in order and stops at its first in-image foreground pixel (the torch search evaluates
candidates in chunks), and the transfer reads every test pixel's dataset cell in one pass, searching each
background cell once per view (a memo stamped with the view, so it is never cleared).
"""

import numpy as np
from numba import njit

__all__ = ["first_hit_labels", "transfer_pixels"]


@njit(cache=True, nogil=True)
def _search(lab, v, a, b, dr, dc):
    """Label of the first foreground candidate ``(a + dr[t], b + dc[t])`` of image ``v``, ``-1`` if none."""
    H, W = lab.shape[1], lab.shape[2]
    for t in range(dr.shape[0]):
        r, c = a + dr[t], b + dc[t]
        if 0 <= r < H and 0 <= c < W and lab[v, r, c] >= 0:
            return lab[v, r, c]
    return -1


@njit(cache=True, nogil=True)
def first_hit_labels(lab, view, ii, jj, dr, dc, out):
    """``out[q]`` = label of the first foreground candidate of query ``(view, ii, jj)[q]`` (``-1`` if none).

    Args:
        lab: ``[V, H, W]`` integer label images, negative = background.
        view, ii, jj: ``[Q]`` int64 queries (may lie off the image).
        dr, dc: ``[T]`` int64 candidate offsets in search order.
        out: ``[Q]`` int64 result.
    """
    for q in range(ii.shape[0]):
        out[q] = _search(lab, view[q], ii[q], jj[q], dr, dc)


@njit(cache=True, nogil=True)
def transfer_pixels(sil, lab, filled, use_filled, rowmap, colmap, dr, dc, out):
    """Label of every test pixel through the separable map (:func:`bishtorch.ops.transfer.transfer_labels`).

    Args:
        sil: ``[V, H, W]`` bool test silhouettes.
        lab: ``[V, Hd, Wd]`` integer dataset label images, negative = background.
        filled: ``[V, Hd, Wd]`` fill of in-image background cells, read when ``use_filled``.
        rowmap, colmap: ``[V, H]``, ``[V, W]`` int64 dataset row / column, ``-1`` = uncovered.
        dr, dc: ``[T]`` int64 search offsets in order.
        out: ``[V, H, W]`` int64 result, ``-1`` = test background or uncovered.
    """
    V, H, W = sil.shape
    Hd, Wd = lab.shape[1], lab.shape[2]
    Wg = max(Wd, colmap.max() + 1)
    Hg = max(Hd, rowmap.max() + 1)
    memo = np.empty(Hg * Wg, np.int64)
    memo_view = np.full(Hg * Wg, -1, np.int64)
    for v in range(V):
        for i in range(H):
            r = rowmap[v, i]
            for j in range(W):
                c = colmap[v, j]
                if not sil[v, i, j] or r < 0 or c < 0:
                    out[v, i, j] = -1
                elif r < Hd and c < Wd and lab[v, r, c] >= 0:
                    out[v, i, j] = lab[v, r, c]
                elif use_filled and r < Hd and c < Wd:
                    out[v, i, j] = filled[v, r, c]
                else:
                    k = r * Wg + c
                    if memo_view[k] != v:
                        memo_view[k] = v
                        memo[k] = _search(lab, v, r, c, dr, dc)
                    out[v, i, j] = memo[k]
