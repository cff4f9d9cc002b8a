"""1-D bi-class symmetric Hausdorff distance between image rows (bish_spec.md section 4).

A row is the set ``A`` of its foreground columns, border columns ``0`` and ``W-1`` excluded. Its
background class is ``Ā = {x : min(A)-1 <= x <= max(A)+1, x not in A}`` (the holes plus one exterior
pixel per side). With ``h`` the directed Hausdorff distance on integer columns::

    d(A, B) = max(h(A, B), h(B, A), h(Ā, B̄), h(B̄, Ā))

Two exact evaluations are provided:

* dense (section 4.3): per-row distance transforms by ``cummax`` / ``cummin`` and masked maxima over
  ``W``; simple, good on a GPU (:func:`row_distance`, :func:`pairwise_row_distance`);
* run based (section 10.7): ``h(A, B) = max`` over the runs ``[s, e]`` of ``A`` of the range maximum of
  ``DT_B`` on ``[s, e]``, read from a sparse table of range maxima in two look-ups per run
  (:func:`range_max_table`, :func:`run_queries`, :func:`pairwise_directed_runs`). It touches a few
  numbers per row pair instead of ``4 W`` and is what the fast matcher uses.

Empty rows have no defined distance (the released code never evaluates one); every function here
returns :data:`BIG` for a pair with an empty row.
"""

from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.checks import check_tensor

BIG = 32767
"""Sentinel distance for a pair involving an empty row (and "no foreground" in distance transforms).
It fits int16 and exceeds every real distance (``<= W - 1``)."""


class RowFeatures(NamedTuple):
    """Per-row quantities that pairwise distances reuse.

    Attributes:
        fg: ``[*, W]`` bool foreground ``F``, border columns cleared.
        bg: ``[*, W]`` bool background class ``B`` (all False for an empty row).
        dt_fg: ``[*, W]`` int16 distance to the nearest ``F`` column (:data:`BIG` if none).
        dt_bg: ``[*, W]`` int16 distance to the nearest ``B`` column (:data:`BIG` if none).
        empty: ``[*]`` bool, True where the row has no foreground.
    """

    fg: Tensor
    bg: Tensor
    dt_fg: Tensor
    dt_bg: Tensor
    empty: Tensor


def clear_border(rows: Tensor) -> Tensor:
    """Copy of bool ``rows [*, W]`` with columns ``0`` and ``W-1`` set to False."""
    rows = torch.as_tensor(rows).to(torch.bool).clone()
    rows[..., 0] = False
    rows[..., -1] = False
    return rows


def distance_transform_1d(mask: Tensor) -> Tensor:
    """Exact 1-D distance transform ``DT(x) = min_{y: mask(y)} |x - y|``.

    Args:
        mask: ``[*, W]`` bool.

    Returns:
        ``[*, W]`` int32, :data:`BIG` everywhere for an all-False row.
    """
    x = torch.arange(mask.shape[-1], device=mask.device, dtype=torch.int32)
    left = torch.where(mask, x, -BIG).cummax(-1).values  # last fg column at or left of x
    left_f = torch.where(mask.flip(-1), x, -BIG).cummax(-1).values  # same on the mirrored row
    return torch.minimum(x - left, (x - left_f).flip(-1)).clamp_(max=BIG)


def background_class(fg: Tensor) -> Tensor:
    """Background class ``Ā`` of bool rows ``fg [*, W]`` (holes plus one exterior pixel per side).

    ``fg`` must already have its border columns cleared, so ``min-1`` and ``max+1`` stay inside.
    """
    W = fg.shape[-1]
    x = torch.arange(W, device=fg.device)
    any_fg = fg.any(-1, keepdim=True)
    first = torch.where(fg, x, W).amin(-1, keepdim=True)
    last = torch.where(fg, x, -1).amax(-1, keepdim=True)
    return ~fg & (x >= first - 1) & (x <= last + 1) & any_fg


def row_features(rows: Tensor) -> RowFeatures:
    """Foreground, background class and both distance transforms of bool ``rows [*, W]``."""
    fg = clear_border(rows)
    bg = background_class(fg)
    return RowFeatures(fg, bg, distance_transform_1d(fg).to(torch.int16),
                       distance_transform_1d(bg).to(torch.int16), ~fg.any(-1))


def directed_hausdorff(mask_a: Tensor, dt_b: Tensor) -> Tensor:
    """``h(A, B) = max_{x in A} DT_B(x)``; ``-1`` for an empty ``A``. Broadcasts ``[*, W]`` -> ``[*]``."""
    neg = torch.tensor(-1, dtype=dt_b.dtype, device=dt_b.device)
    return torch.where(mask_a, dt_b, neg).amax(-1)


def feature_distance(fa: RowFeatures, fb: RowFeatures) -> Tensor:
    """Bi-class distance from precomputed features, broadcasting leading dims; int32 ``[*]``."""
    d = torch.maximum(
        torch.maximum(directed_hausdorff(fa.fg, fb.dt_fg), directed_hausdorff(fb.fg, fa.dt_fg)),
        torch.maximum(directed_hausdorff(fa.bg, fb.dt_bg), directed_hausdorff(fb.bg, fa.dt_bg)),
    ).to(torch.int32)
    return torch.where(fa.empty | fb.empty, torch.full_like(d, BIG), d)


def row_distance(a: Tensor, b: Tensor) -> Tensor:
    """1-D bi-class symmetric Hausdorff distance between bool rows (spec section 4.1).

    Args:
        a: ``[*, W]`` bool rows (numpy or torch); border columns are ignored.
        b: ``[*, W]`` bool rows, broadcastable against ``a``.

    Returns:
        ``[*]`` int32 distances on ``a``'s device; :data:`BIG` where either row is empty.

    Example:
        >>> a = torch.zeros(256, dtype=torch.bool); a[10:31] = True
        >>> b = a.clone(); b[19:22] = False
        >>> int(row_distance(a, b))
        11
    """
    dims: dict = {}
    a = check_tensor("a", a, ("*", "W"), "bool", dims=dims)
    b = check_tensor("b", b, ("*", "W"), "bool", dims=dims).to(a.device)
    return feature_distance(row_features(a), row_features(b))


def pairwise_row_distance(fa: RowFeatures, fb: RowFeatures, max_bytes: int = 2**28) -> Tensor:
    """All-pairs dense distances between two row sets.

    Args:
        fa: features of ``[P, W]`` rows.
        fb: features of ``[Q, W]`` rows.
        max_bytes: bound on the ``[p, Q, W]`` intermediate; the ``P`` axis is chunked to respect it.

    Returns:
        ``[P, Q]`` int32 distances (:data:`BIG` for pairs with an empty row).
    """
    P, W = fa.fg.shape
    Q = fb.fg.shape[0]
    step = max(1, max_bytes // max(1, 4 * Q * W))
    out = []
    for s in range(0, P, step):
        part = RowFeatures(*(t[s:s + step].unsqueeze(1) for t in fa))  # [p, 1, W]
        out.append(feature_distance(part, RowFeatures(*(t.unsqueeze(0) for t in fb))))  # [p, Q]
    if not out:
        return torch.zeros(0, Q, dtype=torch.int32, device=fa.fg.device)
    return torch.cat(out, 0)


# ----------------------------------------------------------------------------------------------------
# Run-based evaluation: sparse tables of range maxima of the distance transforms (spec section 10.7).
# ----------------------------------------------------------------------------------------------------


def num_levels(W: int) -> int:
    """Number of sparse-table levels for rows of width ``W`` (``floor(log2 W) + 1``)."""
    return max(1, int(W).bit_length())


def range_max_table(feats: RowFeatures) -> Tensor:
    """Sparse tables of range maxima of ``dt_fg`` and ``dt_bg``, flattened and transposed.

    Level ``k`` holds ``max(DT[x .. x + 2^k - 1])`` (values past the row end are never queried).

    Args:
        feats: features of ``[N, W]`` rows.

    Returns:
        ``[2 * L * W, N]`` int16, ``L = num_levels(W)``; row ``(c * L + k) * W + x`` is class ``c``
        (0 = foreground DT, 1 = background-class DT), level ``k``, start column ``x``. The bank axis
        is last so that gathering a few table rows reads contiguous memory.
    """
    N, W = feats.fg.shape
    L = num_levels(W)
    table = torch.empty(2, L, W, N, dtype=torch.int16, device=feats.fg.device)
    table[0, 0] = feats.dt_fg.t()
    table[1, 0] = feats.dt_bg.t()
    for k in range(1, L):
        h = 1 << (k - 1)
        torch.maximum(table[:, k - 1, : W - h], table[:, k - 1, h:], out=table[:, k, : W - h])
        table[:, k, W - h:] = table[:, k - 1, W - h:]  # never queried
    return table.view(2 * L * W, N)


def _runs(mask: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Maximal runs of True in bool ``mask [N, W]``: (row, start, end) int64 ``[R]`` each, row-major."""
    m = mask.to(torch.int8)
    pad = torch.zeros(m.shape[0], 1, dtype=torch.int8, device=m.device)
    diff = torch.diff(torch.cat([pad, m, pad], 1), dim=1)  # [N, W+1]
    r_s, s = torch.nonzero(diff == 1, as_tuple=True)
    _, e = torch.nonzero(diff == -1, as_tuple=True)
    return r_s, s, e - 1


def run_queries(feats: RowFeatures) -> tuple[Tensor, Tensor]:
    """Flat look-up indices into another row set's :func:`range_max_table` for ``h(X, .)``.

    For every run ``[s, e]`` of the foreground (class 0) and of the background class (class 1) of each
    row, two indices ``(c*L + k)*W + s`` and ``(c*L + k)*W + e - 2^k + 1`` with ``k = floor(log2(e-s+1))``.
    The maximum of the looked-up values over all indices of a row ``a`` in the table of row ``b`` is
    ``max(h(F_a, F_b), h(B_a, B_b))``.

    Args:
        feats: features of ``[N, W]`` rows.

    Returns:
        idx: ``[Q]`` int64 flat indices, grouped by row (row-major).
        row: ``[Q]`` int64 the row each index belongs to (non-decreasing). Empty rows have none.
    """
    W = feats.fg.shape[-1]
    L = num_levels(W)
    rows, idx = [], []
    for c, mask in enumerate((feats.fg, feats.bg)):
        r, s, e = _runs(mask)
        k = torch.floor(torch.log2((e - s + 1).double())).long()
        base = (c * L + k) * W
        rows += [r, r]
        idx += [base + s, base + e - (1 << k) + 1]
    row, idx = torch.cat(rows), torch.cat(idx)
    span = 2 * L * W
    key = torch.unique(row * span + idx)  # sorted by row, duplicates (1-px runs, 2^k runs) dropped
    return key % span, key // span


def pairwise_directed_runs(table: Tensor, idx: Tensor, row: Tensor, n_rows: int,
                           max_bytes: int = 2**28) -> Tensor:
    """``out[a, b] = max(h(F_a, F_b), h(B_a, B_b))`` from ``a``'s run queries and ``b``'s table.

    Rows of ``a`` are bucketed by their number of look-ups (powers of two) and padded inside a bucket
    by repeating their first index, so one long row does not inflate the others; each look-up column
    is gathered and folded into a running maximum.

    Args:
        table: ``[2*L*W, Nb]`` int16 from :func:`range_max_table` of the ``b`` rows.
        idx, row: from :func:`run_queries` of the ``a`` rows.
        n_rows: number of ``a`` rows ``Na``.
        max_bytes: bound on the ``[rows, Nb]`` gather buffers per chunk.

    Returns:
        ``[Na, Nb]`` int16; ``-1`` for an empty ``a`` row (no look-ups).
    """
    Nb = table.shape[1]
    out = torch.full((n_rows, Nb), -1, dtype=table.dtype, device=table.device)
    counts = torch.bincount(row, minlength=n_rows)
    if idx.numel() == 0:
        return out
    first = torch.cumsum(counts, 0) - counts  # offset of each row's first look-up
    bucket = torch.where(counts > 0, torch.ceil(torch.log2(counts.clamp(min=1).double())).long(), -1)
    for b in torch.unique(bucket).tolist():
        if b < 0:
            continue
        sel = torch.nonzero(bucket == b).squeeze(1)  # rows of this bucket
        q = 1 << b
        j = torch.arange(q, device=idx.device)
        pos = first[sel, None] + torch.where(j < counts[sel, None], j, 0)  # [n, q] padded by repeats
        look = idx[pos]  # [n, q]
        step = max(1, max_bytes // max(1, 4 * Nb))
        for s in range(0, sel.numel(), step):
            lk = look[s:s + step]
            acc = table.index_select(0, lk[:, 0])  # [n', Nb]
            buf = torch.empty_like(acc)
            for c in range(1, q):  # running maximum: no [n', q, Nb] intermediate
                torch.index_select(table, 0, lk[:, c], out=buf)
                torch.maximum(acc, buf, out=acc)
            out[sel[s:s + step]] = acc
    return out


def pairwise_row_distance_runs(fa: RowFeatures, fb: RowFeatures, max_bytes: int = 2**28) -> Tensor:
    """All-pairs distances ``[P, Q]`` int32 by the run-based method (same values as the dense one)."""
    ta, tb = range_max_table(fa), range_max_table(fb)
    ia, ra = run_queries(fa)
    ib, rb = run_queries(fb)
    ab = pairwise_directed_runs(tb, ia, ra, fa.fg.shape[0], max_bytes)  # [P, Q]
    ba = pairwise_directed_runs(ta, ib, rb, fb.fg.shape[0], max_bytes)  # [Q, P]
    d = torch.maximum(ab, ba.t()).to(torch.int32)
    empty = fa.empty[:, None] | fb.empty[None, :]
    return torch.where(empty, torch.full_like(d, BIG), d)
