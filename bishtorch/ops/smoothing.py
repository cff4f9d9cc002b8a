"""Final label smoothing on the kNN graph (bish_spec.md section 9; golden NOTES item 0).

Graph: ``K = min(50, N)`` nearest neighbours including the point itself, ``s_ij = log10(1.1) - log10(d^2 + 0.1)``.
Unary: ``U_i(l) = log10(1.1) - log10(p_i(l) + 0.1)`` with ``p_i(l)`` the normalised vote (0 if absent); a point
without any vote has ``p = 1/|L|`` for every label. Labels: the set present in the input labelling, in order of
first appearance (point index order). A Jacobi sweep gives every point the **first** label of that set that
minimises ``U_i(l) - 2 * w * sum_{j in kNN(i)} s_ij [old_j = l]`` (``w = 0.1``).

``"fidelity"``: exactly one sweep (the released loop always stops after its first pass, NOTES item 0).
``"clean"``: sweeps until the labelling stops changing, at most ``max_iter``.
"""

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from bishtorch.checks import check_int_arg, check_tensor
from bishtorch.errors import InputError

MODES = ("fidelity", "clean")
LOG11 = 0.04139268515822508  # log10(1.1)


class KnnGraph(NamedTuple):
    """kNN graph of a point cloud.

    Attributes:
        idx: ``[N, K]`` int64 neighbour indices sorted by distance (the point itself included).
        d2: ``[N, K]`` float64 squared distances.
    """

    idx: Tensor
    d2: Tensor


def knn_graph(points: Tensor, k: int = 50, chunk: int = 1024) -> KnnGraph:
    """Exact kNN (self included) in float64: a k-d tree on CPU (scipy, torch's thread count), chunked brute force
    elsewhere.

    Args:
        points: ``[N, 3]`` float.
        k: neighbours per point (clamped to ``N``).
        chunk: query rows per block of the brute-force path (memory ``chunk x N``).
    """
    check_tensor("points", points, ("N", 3), "float", True)
    check_int_arg("k", k, 1)
    N = points.shape[0]
    k = min(k, N)
    if points.device.type == "cpu" and N > 0:
        from scipy.spatial import cKDTree

        pn = points.detach().double().numpy()
        d, i = cKDTree(pn).query(pn, k=k, workers=torch.get_num_threads())  # queries are independent: same result
        d, i = np.asarray(d).reshape(N, k), np.asarray(i).reshape(N, k)
        return KnnGraph(torch.from_numpy(i).long(), torch.from_numpy(d * d))
    p = points.double()
    idx = torch.empty(N, k, dtype=torch.long, device=points.device)
    d2 = torch.empty(N, k, dtype=torch.float64, device=points.device)
    for s in range(0, N, chunk):
        dd = ((p[s : s + chunk, None, :] - p[None, :, :]) ** 2).sum(-1)  # [c, N]
        val, ind = torch.topk(dd, k, dim=1, largest=False, sorted=True)
        idx[s : s + chunk], d2[s : s + chunk] = ind, val
    return KnnGraph(idx, d2)


def label_set(labels: Tensor) -> Tensor:
    """Distinct values of ``labels [N]`` in order of first appearance."""
    uniq, inv = torch.unique(labels, return_inverse=True)
    first = torch.full((uniq.numel(),), labels.numel(), dtype=torch.long, device=labels.device)
    first = first.scatter_reduce(0, inv, torch.arange(labels.numel(), device=labels.device), reduce="amin")
    return uniq[torch.argsort(first)]


def unary_terms(probs: Tensor, voted: Tensor, lset: Tensor, num_labels: int) -> Tensor:
    """``[N, |L|]`` float64 unary ``U_i(l)`` for the labels of ``lset``.

    Args:
        probs: ``[N, num_labels + 1]`` normalised votes (column ``num_labels`` = white, label ``-1``).
        voted: ``[N]`` bool, points with at least one vote.
        lset: ``[|L|]`` label values (``-1`` = white).
        num_labels: number of real labels.
    """
    col = torch.where(lset >= 0, lset, num_labels)
    p = probs.double()[:, col]  # [N, |L|]
    u = LOG11 - torch.log10(p + 0.1)
    const = LOG11 - torch.log10(torch.tensor(1.0 / lset.numel() + 0.1, dtype=torch.float64, device=p.device))
    return torch.where(voted[:, None], u, const)


def smooth_labels(
    points: Tensor,
    labels: Tensor,
    probs: Tensor,
    voted: Tensor,
    num_labels: int,
    mode: str = "fidelity",
    k: int = 50,
    weight: float = 0.1,
    max_iter: int = 100,
    graph: KnnGraph | None = None,
) -> Tensor:
    """Smooth point labels by Jacobi sweeps of the code's energy.

    Args:
        points: ``[N, 3]`` float test cloud.
        labels: ``[N]`` int64 labels after voting and 1-NN fill (``-1`` = white).
        probs: ``[N, num_labels + 1]`` normalised votes (``Votes.votes``).
        voted: ``[N]`` bool, points with at least one vote.
        num_labels: number of real labels.
        mode: ``"fidelity"`` (one sweep) or ``"clean"`` (to convergence, at most ``max_iter`` sweeps).
        k, weight: graph size and pairwise weight.
        graph: optional precomputed :func:`knn_graph`.

    Returns:
        ``[N]`` int64 smoothed labels.
    """
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    check_int_arg("num_labels", num_labels, 1)
    dims: dict = {}
    check_tensor("points", points, ("N", 3), "float", True, dims)
    check_tensor("labels", labels, ("N",), "int", dims=dims, low=-1, high=num_labels - 1)
    check_tensor("probs", probs, ("N", num_labels + 1), "float", True, dims)
    check_tensor("voted", voted, ("N",), "bool", dims=dims)
    N = labels.shape[0]
    if N == 0:
        return labels.clone()
    g = knn_graph(points, k) if graph is None else graph
    s = LOG11 - torch.log10(g.d2 + 0.1)  # [N, K]
    lset = label_set(labels)
    U = unary_terms(probs, voted, lset, num_labels)  # [N, |L|]
    # position of each label value in lset
    pos = torch.searchsorted(torch.sort(lset).values, labels)
    perm = torch.argsort(lset)
    cur = perm[pos]  # [N] index into lset
    n_iter = 1 if mode == "fidelity" else max_iter
    for _ in range(n_iter):
        S = torch.zeros(N, lset.numel(), dtype=torch.float64, device=labels.device)
        S.scatter_add_(1, cur[g.idx], s)  # [N, |L|]
        new = (U - 2.0 * weight * S).argmin(1)
        if torch.equal(new, cur):
            break
        cur = new
    return lset[cur]
