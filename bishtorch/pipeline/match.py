"""Matching stage: slab pairs of selected matches, retrieval with deterministic ties, categorization scores."""

import torch
from torch import Tensor

from bishtorch.checks import check_choice, check_int_arg, check_tensor
from bishtorch.errors import InputTypeError
from bishtorch.ops.confidence import slab_cost_matrix
from bishtorch.ops.slab_dp import slab_dp, slab_dp_backtrack_batch
from bishtorch.structures import Slabs


def select_slabs(slabs: Slabs, idx: Tensor) -> Slabs:
    """Slabs of the images ``idx`` (``[*]`` indices into the leading axis)."""
    if not isinstance(slabs, Slabs):
        raise InputTypeError(f"slabs: expected Slabs, got {type(slabs).__name__}")
    check_tensor("idx", idx, None, "int", low=-len(slabs.n), high=len(slabs.n) - 1)
    return Slabs(*(t[idx] for t in slabs))


def argmin_first(D: Tensor, rank: Tensor | None = None) -> Tensor:
    """Arg-min over the last axis with ties to the smallest ``rank`` (default: the smallest index).

    Args:
        D: ``[*, M]`` integer distances.
        rank: ``[M]`` tie-break order (the released code's directory order in fidelity runs of the golden set).

    Returns:
        ``[*]`` int64 indices.
    """
    check_tensor("D", D, ("*", "M"), "int")
    M = D.shape[-1]
    if rank is not None:
        check_tensor("rank", rank, (M,), "int")
    r = torch.arange(M, device=D.device) if rank is None else rank.to(D.device).long()
    return (D.long() * M + r).argmin(-1)


def matched_pairs(test: Slabs, bank: Slabs, C: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Back-tracked slab pairs of ``V`` (test image, matched bank image) pairs, one direction.

    Args:
        test: test slabs ``[V, Kt]``.
        bank: the matched bank slabs ``[V, Kd]`` (one per test image).
        C: optional ``[V, Kt, Kd]`` :func:`slab_cost_matrix` of the pairs (computed when omitted).

    Returns:
        ``pairs [V, P, 2]`` (-1 padded, the released code's order) and DP costs ``[V]``.
    """
    C = slab_cost_matrix(test, bank) if C is None else C
    return slab_dp_backtrack_batch(C, test.n, bank.n), slab_dp(C, test.n, bank.n)


def category_scores(D: Tensor, category_of_image: Tensor, num_categories: int,
                    variant: str = "released") -> Tensor:
    """Categorization scores of test image sets against per-category (prototype) image sets.

    ``"released"`` (the released code): ``score(c) = sum over test views t of min over images s of c of
    D(t, s)``. ``"symmetric"`` (paper eq. 3 and 5): ``min`` of that sum and ``sum over images s of c of min
    over test views t of D(t, s)``. The test image is BiSH's first argument in both terms. With the released
    code's degenerate DP (fidelity mode, bish_spec.md 6.3) a test view with few slabs costs almost nothing
    against any image, which makes the second term unreliable: use ``"symmetric"`` with the clean mode.

    Args:
        D: ``[B, V, P]`` distances from each cloud's ``V`` test views to ``P`` prototype images; ``inf``
            marks pairs that can never match (masked views, images without slabs). In the symmetric term a
            prototype image that no test view can match is left out of the sum.
        category_of_image: ``[P]`` category index of each prototype image.
        num_categories: ``C``.
        variant: ``"released"`` or ``"symmetric"``.

    Returns:
        ``[B, C]`` float64 scores (smaller is better; ``inf`` for a category without images).
    """
    check_choice("categorization variant", variant, ("released", "symmetric"))
    dims: dict = {}
    check_tensor("D", D, ("B", "V", "P"), dims=dims)
    check_int_arg("num_categories", num_categories, 1)
    check_tensor("category_of_image", category_of_image, (dims["P"],), "int", low=0, high=num_categories - 1)
    B, V, P = D.shape
    d = D.to(torch.float64)
    inf = torch.full((B, V, num_categories), float("inf"), dtype=torch.float64, device=D.device)
    cat = category_of_image.to(D.device).long()
    per_cat = inf.scatter_reduce(2, cat.expand(B, V, P), d, reduce="amin", include_self=True)  # [B, V, C]
    score = per_cat.sum(1)                                                                   # [B, C]
    if variant == "symmetric":
        col_min = d.amin(1)                                                                  # [B, P]
        col_min = torch.where(torch.isfinite(col_min), col_min, 0.0)
        other = torch.zeros(B, num_categories, dtype=torch.float64, device=D.device)
        other.index_add_(1, cat, col_min)
        has = torch.zeros(num_categories, dtype=torch.bool, device=D.device)
        has[cat] = True
        other = torch.where(has, other, float("inf"))
        score = torch.minimum(score, other)
    return score
