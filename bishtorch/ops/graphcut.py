"""Graph-cut label selection (paper section III-D, step 4; spec A1): alpha-expansion with a Potts term.

Energy of a labelling ``l`` on a kNN graph (directed edges ``i -> j``, ``j in kNN(i)``, ``j != i``)::

    E(l) = sum_i D_i(l_i) + lam * sum_{i -> j} w_ij [l_i != l_j]

with the data term ``D_i(l) = -log(max(q_i(l), floor))``, ``q_i`` the votes of point ``i`` normalised to sum 1
(uniform for a point without votes). Potts is a metric, so every expansion move is a submodular binary
problem solved exactly by one s-t min cut (PyMaxflow). A move is kept only if it lowers the energy, so the
energy never increases. With two labels one cut from the constant labelling is the exact optimum, and that is
what is returned. Not the released code's step (that is :mod:`bishtorch.ops.smoothing`); an optional variant.
Runs on the CPU (maxflow); inputs on any device, output on the input's device.
"""

import math

import numpy as np
import torch
from torch import Tensor

from bishtorch.checks import check_int_arg, check_tensor
from bishtorch.errors import InputError


def data_term(votes: Tensor, floor: float = 1e-3) -> Tensor:
    """``[N, L]`` float64 ``-log(max(q, floor))`` of per-point normalised ``votes [N, L]`` (uniform if all zero)."""
    v = votes.double().clamp(min=0)
    s = v.sum(1, keepdim=True)
    q = torch.where(s > 0, v / s.clamp(min=1e-300), torch.full_like(v, 1.0 / v.shape[1]))
    return -torch.log(q.clamp(min=floor))


def edges_from_knn(idx: Tensor, weights: Tensor | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Directed edges ``(i, j, w)`` of a kNN index table ``[N, K]`` without self loops (w = 1 by default)."""
    N, K = idx.shape
    i = torch.arange(N, device=idx.device)[:, None].expand(N, K)
    w = torch.ones(N, K, dtype=torch.float64, device=idx.device) if weights is None else weights.double()
    keep = idx != i
    return i[keep].cpu().numpy(), idx[keep].cpu().numpy(), w[keep].cpu().numpy()


def potts_energy(labels, unary, ei, ej, ew, lam: float) -> float:
    """Energy of ``labels [N]`` for ``unary [N, L]`` and directed edges ``(ei, ej, ew)``."""
    lab = np.asarray(labels if not isinstance(labels, Tensor) else labels.cpu().numpy(), np.int64)
    U = unary.cpu().numpy() if isinstance(unary, Tensor) else np.asarray(unary)
    return float(U[np.arange(lab.size), lab].sum() + lam * (ew * (lab[ei] != lab[ej])).sum())


def _expand(lab: np.ndarray, alpha: int, U: np.ndarray, ei, ej, ew, lam: float) -> np.ndarray:
    """Best expansion move towards ``alpha`` (x_i = 1: take ``alpha``)."""
    import maxflow

    N = lab.size
    g = maxflow.Graph[float](N, ei.size)
    g.add_nodes(N)
    c1 = U[:, alpha].copy()  # cost of x_i = 1
    c0 = U[np.arange(N), lab].copy()  # cost of x_i = 0
    # pairwise E(x_i, x_j): A = V(li, lj), B = V(li, alpha), C = V(alpha, lj), D = 0
    A = lam * ew * (lab[ei] != lab[ej])
    B = lam * ew * (lab[ei] != alpha)
    C = lam * ew * (lab[ej] != alpha)
    # E = A + (C - A) x_i + (D - C) x_j + (B + C - A - D) (1 - x_i) x_j
    np.add.at(c1, ei, C - A)
    np.add.at(c1, ej, -C)
    for a, b, cap in zip(ei, ej, B + C - A, strict=True):
        if cap > 0:
            g.add_edge(int(a), int(b), float(cap), 0.0)
    shift = np.minimum(c0, c1)
    for n in range(N):
        g.add_tedge(n, float(c1[n] - shift[n]), float(c0[n] - shift[n]))
    g.maxflow()
    x = np.array([g.get_segment(n) for n in range(N)], dtype=bool)
    out = lab.copy()
    out[x] = alpha
    return out


def alpha_expansion(
    unary: Tensor,
    idx: Tensor,
    lam: float = 1.0,
    weights: Tensor | None = None,
    init: Tensor | None = None,
    max_cycles: int = 10,
) -> Tensor:
    """Minimise the Potts energy by alpha-expansion.

    Args:
        unary: ``[N, L]`` data term.
        idx: ``[N, K]`` kNN indices (self entries are ignored).
        lam: Potts weight.
        weights: optional ``[N, K]`` edge weights (default 1).
        init: optional ``[N]`` initial labelling (default arg-min of ``unary``).
        max_cycles: bound on the number of sweeps over all labels.

    Returns:
        ``[N]`` int64 labelling on ``unary``'s device.
    """
    dims: dict = {}
    check_tensor("unary", unary, ("N", "L"), "float", True, dims)
    check_tensor("idx", idx, ("N", "K"), "int", dims=dims, low=-1, high=dims["N"] - 1)
    if weights is not None:
        check_tensor("weights", weights, ("N", "K"), "float", True, dims)
    if init is not None:
        check_tensor("init", init, ("N",), "int", dims=dims, low=0, high=dims["L"] - 1)
    if not (isinstance(lam, int | float) and not isinstance(lam, bool) and math.isfinite(lam) and lam >= 0):
        raise InputError(f"lam: expected a finite number >= 0, got {lam!r}")
    check_int_arg("max_cycles", max_cycles, 1)
    N, L = unary.shape
    U = unary.detach().double().cpu().numpy()
    ei, ej, ew = edges_from_knn(idx, weights)
    if L == 2 and init is None:
        lab = _expand(
            np.zeros(N, np.int64), 1, U, ei, ej, ew, lam
        )  # exact: one cut from the constant labelling
        return torch.as_tensor(lab, device=unary.device)
    lab = U.argmin(1) if init is None else init.cpu().numpy().astype(np.int64)
    e = potts_energy(lab, U, ei, ej, ew, lam)
    for _ in range(max_cycles):
        improved = False
        for alpha in range(L):
            cand = _expand(lab, alpha, U, ei, ej, ew, lam)
            ec = potts_energy(cand, U, ei, ej, ew, lam)
            if ec < e - 1e-12:
                lab, e, improved = cand, ec, True
        if not improved:
            break
    return torch.as_tensor(lab, device=unary.device)


def graphcut_labels(
    points: Tensor, votes: Tensor, k: int = 10, lam: float = 0.5, floor: float = 1e-3, max_cycles: int = 10
) -> Tensor:
    """Point labels by alpha-expansion on the kNN graph with the votes as data term.

    Args:
        points: ``[N, 3]`` test cloud.
        votes: ``[N, L]`` votes (any scale; normalised per point; drop the white column before).
        k: kNN size (self included, so ``k - 1`` edges per point).
        lam, floor, max_cycles: Potts weight, probability floor of the data term, sweep bound.

    Returns:
        ``[N]`` int64 labels.
    """
    from bishtorch.ops.smoothing import knn_graph

    dims: dict = {}
    check_tensor("points", points, ("N", 3), "float", True, dims)
    check_tensor("votes", votes, ("N", "L"), "float", True, dims, low=0)
    g = knn_graph(points, k)
    return alpha_expansion(data_term(votes, floor), g.idx, lam, init=None, max_cycles=max_cycles)
