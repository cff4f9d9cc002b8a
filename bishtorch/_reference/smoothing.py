"""Slow, obvious twin of :mod:`bishtorch.ops.smoothing`: per-point loops over a sorted neighbour list."""

import math

import numpy as np


def smooth_labels_naive(
    points,
    labels,
    votes,
    voted,
    mode: str = "fidelity",
    k: int = 50,
    weight: float = 0.1,
    max_iter: int = 100,
):
    """Jacobi sweeps of the code's energy.

    Args:
        points: ``[N, 3]``.
        labels: ``[N]`` labels after voting (``-1`` = white).
        votes: list of ``{label: normalised vote}`` per point.
        voted: ``[N]`` bool.
        mode: ``"fidelity"`` one sweep, ``"clean"`` until no change (at most ``max_iter``).
    """
    pts = np.asarray(points, np.float64)
    cur = [int(x) for x in labels]
    N = len(cur)
    K = min(k, N)
    lset = []
    for x in cur:
        if x not in lset:
            lset.append(x)
    nbrs = []
    for i in range(N):
        d2 = [float(((pts[i] - pts[j]) ** 2).sum()) for j in range(N)]
        o = sorted(range(N), key=lambda j: d2[j])[:K]
        nbrs.append([(j, math.log10(1.1) - math.log10(d2[j] + 0.1)) for j in o])
    for _ in range(1 if mode == "fidelity" else max_iter):
        new = []
        for i in range(N):
            best, be = None, math.inf
            for lab in lset:
                if voted[i]:
                    u = math.log10(1.1) - math.log10(votes[i].get(lab, 0.0) + 0.1)
                else:
                    u = math.log10(1.1) - math.log10(1.0 / len(lset) + 0.1)
                e = u - 2 * weight * sum(s for j, s in nbrs[i] if cur[j] == lab)
                if e < be:
                    best, be = lab, e
            new.append(best)
        if new == cur:
            break
        cur = new
    return np.array(cur, np.int64)
