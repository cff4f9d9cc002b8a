"""Slow, obvious twin of :mod:`bishtorch.ops.votes`: per-point dictionaries filled view by view in ``order``,
pixels row-major, then a stable sort by decreasing vote (first-voted-first on ties), then 1-NN fill."""

import numpy as np


def vote_labels_naive(points, index, labels, weights, order=None, mode: str = "fidelity"):
    """Returns ``(point_labels [N], voted [N] bool, votes: list of {label: normalised vote})``.

    ``label -1`` = white (a class in fidelity mode, skipped in clean mode).
    """
    index, labels, weights = np.asarray(index), np.asarray(labels), np.asarray(weights)
    points = np.asarray(points, np.float64)
    V, H, W = index.shape
    N = points.shape[0]
    order = range(V) if order is None else [int(o) for o in order]
    votes = [dict() for _ in range(N)]
    total = 0.0
    for v in order:
        for i in range(H):
            for j in range(W):
                k = int(index[v, i, j])
                if k < 0:
                    continue
                lab = int(labels[v, i, j])
                if mode == "clean" and lab < 0:
                    continue
                w = float(weights[v, i, j])
                votes[k][lab] = votes[k].get(lab, 0.0) + w
                total += w
    out = np.full(N, -1, np.int64)
    voted = np.array([bool(d) for d in votes])
    for k in range(N):
        if votes[k]:
            items = sorted(votes[k].items(), key=lambda kv: -kv[1])  # stable: insertion order on ties
            out[k] = items[0][0]
    for k in range(N):
        if not voted[k] and voted.any():
            best, bd = -1, np.inf
            for j in range(N):
                if voted[j]:
                    d = float(((points[k] - points[j]) ** 2).sum())
                    if d < bd:
                        best, bd = j, d
            out[k] = out[best]
    norm = [{lab: x / total for lab, x in d.items()} for d in votes] if total > 0 else votes
    return out, voted, norm
