"""Numba CPU kernel of :func:`bishtorch.ops.votes.accumulate_votes` (``backend="numba"``).

One pass over the pixels in memory order (views, then rows, then columns): the float64 votes receive
their weights in the same order as torch's serial CPU ``index_add_`` over the kept pixels, so the sums
are bit-identical; the kept weights are also returned in that order for the normaliser.
"""

import numpy as np
from numba import njit

__all__ = ["accumulate"]


@njit(cache=True, nogil=True)
def accumulate(index, labels, weights, rank, num_labels, clean, votes, count, first, kept):
    """Accumulate the votes of ``[V, H*W]`` pixels into ``[N * (L + 1)]`` flat tables.

    Args:
        index: ``[V, HW]`` int visible point id, ``-1`` = background.
        labels: ``[V, HW]`` int transferred label, ``-1`` = white.
        weights: ``[V, HW]`` float weights.
        rank: ``[V]`` int64 position of each view in the voting order.
        num_labels: ``L``; a white pixel votes for column ``L`` unless ``clean`` (then it is skipped).
        votes: ``[N * (L + 1)]`` float64 zeros, receives the summed weights.
        count: ``[N * (L + 1)]`` int64 zeros, receives the vote counts.
        first: ``[N * (L + 1)]`` int64 ``INT64_MAX``, receives the first-vote time ``rank * HW + pixel``.
        kept: ``[V * HW]`` float64 buffer, receives the counted weights in order.

    Returns:
        the number of counted pixels (the used length of ``kept``).
    """
    V, HW = index.shape
    L1 = num_labels + 1
    q = 0
    for v in range(V):
        t0 = rank[v] * HW
        for p in range(HW):
            k = index[v, p]
            if k < 0:
                continue
            lab = labels[v, p]
            if lab < 0:
                if clean:
                    continue
                lab = num_labels
            key = k * L1 + lab
            w = np.float64(weights[v, p])
            votes[key] += w
            count[key] += 1
            first[key] = min(first[key], t0 + p)
            kept[q] = w
            q += 1
    return q
