"""Back-projection votes, arg-max labels and 1-NN fill of unvoted points (bish_spec.md section 8.3).

Every foreground test pixel (index image ``>= 0``) adds its weight ``w`` to the vote of the visible point for
the transferred label. ``"fidelity"``: an uncovered ("white", ``-1``) pixel votes for an extra class, column
``L`` (it can win; the point's label is then ``-1``). ``"clean"``: white pixels are skipped. Votes are divided
by the global sum of the counted weights.

Ties of the arg-max go to the label that was voted first (the code's ``std::sort`` kept first-voted-first).
Votes are added view by view in ``order`` (the code's ``matched_order``), pixels in row-major order, so the
first-vote time of a (point, label) is ``rank(view) * H * W + flat pixel index``. Accumulation is in float64,
in pixel memory order on CPU (torch's serial ``index_add_``, or the numba kernel :mod:`bishtorch.ops._votes_cpu`).

Points without any vote take the label of the nearest voted point (3-D Euclidean, ties by smallest index).
"""

from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.checks import check_int_arg, check_tensor
from bishtorch.errors import InputError, InputTypeError
from bishtorch.ops._backend import to_numpy, use_numba

MODES = ("fidelity", "clean")


class Votes(NamedTuple):
    """Accumulated votes.

    Attributes:
        votes: ``[N, L + 1]`` float64 normalised votes (fidelity: column ``L`` = white; clean: always 0).
        first: ``[N, L + 1]`` int64 first-vote time, ``-1`` where no vote.
        count: ``[N, L + 1]`` int64 number of votes.
        total: ``[]`` float64 sum of all counted weights (the normaliser).
    """

    votes: Tensor
    first: Tensor
    count: Tensor
    total: Tensor


def accumulate_votes(
    index: Tensor,
    labels: Tensor,
    weights: Tensor,
    num_points: int,
    num_labels: int,
    order: Tensor | None = None,
    mode: str = "fidelity",
    backend: str = "auto",
) -> Votes:
    """Scatter-add the per-pixel weights into per-point label votes.

    Args:
        index: ``[V, H, W]`` int visible point id, ``-1`` = background.
        labels: ``[V, H, W]`` int transferred label, ``-1`` = white (uncovered) or background.
        weights: ``[V, H, W]`` float confidence weight.
        num_points: ``N``.
        num_labels: ``L`` (labels are ``0..L-1``).
        order: ``[V]`` view indices in the order votes are added (default ``0..V-1``); only tie-breaking uses it.
        mode: ``"fidelity"`` (white is class ``L``) or ``"clean"`` (white skipped).
        backend: ``"torch"`` (scatter ops, any device), ``"numba"`` (one pass over the pixels,
            :mod:`bishtorch.ops._votes_cpu`; inputs go through the CPU) or ``"auto"`` (numba for CPU tensors when
            it is installed). The same votes (CPU sums in pixel order).

    Returns:
        :class:`Votes`.
    """
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    check_int_arg("num_points", num_points, 0)
    check_int_arg("num_labels", num_labels, 1)
    dims: dict = {}
    check_tensor("index", index, ("V", "H", "W"), "int", dims=dims, low=-1, high=num_points - 1)
    check_tensor("labels", labels, ("V", "H", "W"), "int", dims=dims, low=-1, high=num_labels - 1)
    check_tensor("weights", weights, ("V", "H", "W"), "float", True, dims=dims)
    if order is not None:
        check_tensor("order", order, (dims["V"],), "int", low=0, high=dims["V"] - 1)
    V, H, W = index.shape
    device = index.device
    L1, HW = num_labels + 1, H * W
    if order is None:
        order = torch.arange(V, device=device)
    rank = torch.empty(V, dtype=torch.long, device=device)
    rank[order.long()] = torch.arange(V, device=device)
    big = torch.iinfo(torch.long).max
    if use_numba(backend, device):
        from bishtorch.ops._votes_cpu import accumulate

        votes = torch.zeros(num_points * L1, dtype=torch.float64)
        count = torch.zeros(num_points * L1, dtype=torch.long)
        first = torch.full((num_points * L1,), big, dtype=torch.long)
        kept = torch.empty(V * HW, dtype=torch.float64)
        n = accumulate(to_numpy(index.reshape(V, HW)), to_numpy(labels.reshape(V, HW)),
                       to_numpy(weights.reshape(V, HW)), to_numpy(rank), num_labels, mode == "clean", votes.numpy(),
                       count.numpy(), first.numpy(), kept.numpy())
        votes, count, first, w = (t.to(device) for t in (votes, count, first, kept[:n]))
    else:
        keep = index >= 0
        if mode == "clean":
            keep = keep & (labels >= 0)
        pix = torch.nonzero(keep.reshape(-1))[:, 0]  # [Q] counted pixels in memory order
        lab = labels.reshape(-1)[pix].long()
        key = index.reshape(-1)[pix].long() * L1 + torch.where(lab >= 0, lab, num_labels)
        w = weights.reshape(-1)[pix].double()
        votes = torch.zeros(num_points * L1, dtype=torch.float64, device=device).index_add_(0, key, w)
        count = torch.bincount(key, minlength=num_points * L1)
        time = rank[pix // HW] * HW + pix % HW  # first-vote time of each pixel
        first = torch.full((num_points * L1,), big, dtype=torch.long, device=device)
        first = first.scatter_reduce_(0, key, time, reduce="amin")
    first = torch.where(count > 0, first, -1)
    total = w.sum()
    norm = votes / total if total > 0 else votes
    return Votes(
        norm.reshape(num_points, L1), first.reshape(num_points, L1), count.reshape(num_points, L1), total
    )


def argmax_votes(v: Votes) -> tuple[Tensor, Tensor]:
    """Arg-max label per point, ties to the first-voted label.

    Returns:
        ``(labels, voted)``: ``[N]`` int64 (``-1`` = white won; meaningless where not voted) and ``[N]`` bool.
    """
    if not isinstance(v, Votes):
        raise InputTypeError(f"v: expected Votes (bishtorch.ops.votes.accumulate_votes), got {type(v).__name__}")
    dims: dict = {}
    check_tensor("v.votes", v.votes, ("N", "L1"), "float", dims=dims)
    check_tensor("v.first", v.first, ("N", "L1"), "int", dims=dims)
    check_tensor("v.count", v.count, ("N", "L1"), "int", dims=dims)
    N, L1 = v.votes.shape
    has = v.count > 0
    vals = torch.where(has, v.votes, -torch.inf)
    best = vals.amax(1, keepdim=True)
    big = torch.iinfo(torch.long).max
    cand = has & (vals == best)
    col = torch.where(cand, v.first, big).argmin(1)
    labels = torch.where(col == L1 - 1, -1, col)
    return labels, has.any(1)


def nearest_index(query: Tensor, ref: Tensor, chunk: int = 2048, candidates: int = 8) -> Tensor:
    """Index into ``ref [M, 3]`` of the nearest point of each ``query [Q, 3]`` (float64, ties: smallest index).

    On CPU a k-d tree proposes ``candidates`` neighbours per query, whose squared distances are recomputed
    exactly as the brute force does; a query whose farthest candidate is not clearly farther than the nearest
    (a possible tie outside the candidates) falls back to the brute force. Same result, O(Q log M).
    """
    check_tensor("query", query, ("Q", 3), "float", True)
    check_tensor("ref", ref, ("R", 3), "float", True)
    if query.device.type == "cpu" and query.shape[0] > 0 and ref.shape[0] > candidates:
        from scipy.spatial import cKDTree

        q, r = query.double(), ref.double()
        dist, cand = cKDTree(r.numpy()).query(q.numpy(), k=candidates, workers=torch.get_num_threads())
        cand = torch.from_numpy(cand).long()                                    # [Q, k], by distance
        d2 = ((q[:, None, :] - r[cand]) ** 2).sum(-1)                           # exact, as below
        best = torch.where(d2 == d2.amin(1, keepdim=True), cand, ref.shape[0]).amin(1)
        far = torch.from_numpy(dist[:, -1]) ** 2
        unsure = torch.nonzero(far <= d2.amin(1) * (1 + 1e-9) + 1e-300).flatten()
        if unsure.numel():
            best[unsure] = _nearest_brute(q[unsure], r, chunk)
        return best
    return _nearest_brute(query, ref, chunk)


def _nearest_brute(query: Tensor, ref: Tensor, chunk: int) -> Tensor:
    out = torch.empty(query.shape[0], dtype=torch.long, device=query.device)
    r = ref.double()
    for s in range(0, query.shape[0], chunk):
        q = query[s : s + chunk].double()
        d2 = ((q[:, None, :] - r[None, :, :]) ** 2).sum(-1)  # [q, M]
        out[s : s + chunk] = d2.argmin(1)
    return out


def fill_unvoted(points: Tensor, labels: Tensor, voted: Tensor) -> Tensor:
    """Give every unvoted point the label of its nearest voted point (1-NN in 3-D).

    Args:
        points: ``[N, 3]`` float.
        labels: ``[N]`` int64 labels (read only where ``voted``).
        voted: ``[N]`` bool.

    Returns:
        ``[N]`` int64 labels; unchanged if no point is voted.
    """
    dims: dict = {}
    check_tensor("points", points, ("N", 3), "float", True, dims)
    check_tensor("labels", labels, ("N",), "int", dims=dims)
    check_tensor("voted", voted, ("N",), "bool", dims=dims)
    voted = voted.bool()
    out = labels.clone()
    if voted.all() or not voted.any():
        return out
    src = torch.nonzero(voted)[:, 0]
    dst = torch.nonzero(~voted)[:, 0]
    out[dst] = labels[src[nearest_index(points[dst], points[src])]]
    return out


def vote_labels(
    points: Tensor,
    index: Tensor,
    labels: Tensor,
    weights: Tensor,
    num_labels: int,
    order: Tensor | None = None,
    mode: str = "fidelity",
    backend: str = "auto",
) -> tuple[Tensor, Votes, Tensor]:
    """Votes, arg-max and 1-NN fill in one call (the code's ``-LABELED`` cloud).

    Args:
        points: ``[N, 3]`` test cloud.
        index, labels, weights, order, mode, backend: as in :func:`accumulate_votes`.
        num_labels: ``L``.

    Returns:
        ``(point_labels [N] int64, votes, voted [N] bool)``.
    """
    check_tensor("points", points, ("N", 3), "float", True)
    v = accumulate_votes(index, labels, weights, points.shape[0], num_labels, order, mode, backend)
    lab, voted = argmax_votes(v)
    return fill_unvoted(points, lab, voted), v, voted
