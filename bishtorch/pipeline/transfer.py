"""Label transfer stage: from matched (test view, bank view) pairs to per-point labels (bish_spec.md 8-9).

:func:`transfer_and_vote` back-tracks the slab pairs of each match, builds the separable pixel map, transfers
the bank labels to the test foreground, weighs every pixel, and votes on the visible points (arg-max, then
1-NN fill of unseen points). :func:`fuse` runs the final labelling (the released kNN smoothing or a graph cut).
The golden ``pipeline`` check runs these same two functions.
"""

from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.checks import trusted
from bishtorch.errors import InputError
from bishtorch.ops.confidence import confidence_weights, slab_cost_matrix
from bishtorch.ops.graphcut import graphcut_labels
from bishtorch.ops.slabs import HV, SlabsHV
from bishtorch.ops.smoothing import smooth_labels
from bishtorch.ops.transfer import pixel_map, transfer_labels
from bishtorch.ops.votes import Votes, vote_labels
from bishtorch.pipeline.match import matched_pairs


class TransferResult(NamedTuple):
    """Outputs of :func:`transfer_and_vote` for ``V`` views of one cloud of ``N`` points.

    Attributes:
        labels_voted: ``[N]`` arg-max labels after the 1-NN fill (-1 = "white" won, fidelity only).
        votes: the accumulated votes.
        voted: ``[N]`` bool, points with at least one vote.
        transferred: ``[V, H, W]`` transferred label images (-1 = background or not covered).
        P, w: ``[V, H, W]`` penalty and weight maps.
    """

    labels_voted: Tensor
    votes: Votes
    voted: Tensor
    transferred: Tensor
    P: Tensor
    w: Tensor


def transfer_and_vote(points: Tensor, index: Tensor, test: SlabsHV, match: SlabsHV, match_labels: Tensor,
                      num_labels: int, mode: str = "fidelity", order: Tensor | None = None,
                      view_weight: Tensor | None = None) -> TransferResult:
    """Transfer labels from the matched bank views and vote on the points.

    Args:
        points: ``[N, 3]`` test cloud.
        index: ``[V, H, W]`` test index images (-1 background).
        test: test slabs ``[V, K_t]`` of both directions.
        match: slabs ``[V, K_d]`` of the bank view matched by each test view, both directions.
        match_labels: ``[V, H, W]`` label images of those bank views (-1 background).
        num_labels: ``L`` labels of the category.
        mode: ``"fidelity"`` or ``"clean"``.
        order: ``[V]`` order in which the views vote (ties in the arg-max go to the first-voted label);
            default: view order.
        view_weight: optional ``[V]`` factor on every pixel weight of each view (top-k retrieval: a test view
            enters once per retrieved bank view).
    """
    C = HV(*(slab_cost_matrix(t, m) for t, m in zip(test, match, strict=True)))   # shared by DP and weights
    (ph, ch), (pv, cv) = (matched_pairs(t, m, c) for t, m, c in zip(test, match, C, strict=True))
    H, W = index.shape[1:]
    pm = pixel_map(test, match, HV(ph, pv), H, W)
    transferred = transfer_labels(index >= 0, match_labels, pm, mode)
    conf = confidence_weights(test, match, HV(ph, pv), HV(ch, cv), mode, C=C)
    w = conf.w if view_weight is None else conf.w * view_weight.to(conf.w)[:, None, None]
    with trusted():                                   # all made here from the segmenter's validated inputs
        lab, votes, voted = vote_labels(points, index, transferred, w, num_labels, order, mode)
    return TransferResult(lab, votes, voted, transferred, conf.P, conf.w)


def fuse(points: Tensor, result: TransferResult, num_labels: int, fusion: str = "knn", mode: str = "fidelity",
         graphcut_k: int = 10, graphcut_lambda: float = 0.5) -> Tensor:
    """Final point labels ``[N]``: ``"knn"`` = the released code's smoothing (one sweep in fidelity mode, to
    convergence in clean mode), ``"graphcut"`` = alpha-expansion with a Potts term on the kNN graph."""
    with trusted():                                   # the votes of transfer_and_vote, on its validated points
        if fusion == "knn":
            return smooth_labels(points, result.labels_voted, result.votes.votes, result.voted, num_labels, mode)
        if fusion == "graphcut":
            return graphcut_labels(points, result.votes.votes[:, :num_labels], k=graphcut_k, lam=graphcut_lambda)
    raise InputError(f"fusion: expected 'knn' or 'graphcut', got {fusion!r}")


def vote_order(dist: Tensor) -> Tensor:
    """Views in ascending match distance, stable (the released code sorts its matches the same way; its order
    among equal distances is unspecified)."""
    return torch.argsort(dist, stable=True)
