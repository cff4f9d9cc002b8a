"""BiSH image-to-image distance: slab cost matrices plus the slab DP, both directions (spec 6.5, 10).

``D(t, s) = cost_h(t, s) + cost_v(t, s)`` for every test image ``t`` and bank image ``s``. The slab
costs are computed by the run-based method of :mod:`bishtorch.ops.hausdorff` (two range-maximum
look-ups per run, bank tables prepared once, :func:`prepare_slabs`); ``method="dense"`` gives the
same numbers by masked maxima over ``W`` (simpler, the GPU-friendly form of spec 10.2). The slab DP runs in
torch (:func:`~bishtorch.ops.slab_dp.slab_dp` over full cost blocks, any device) or, for CPU tensors, in the
numba kernels of :mod:`bishtorch.ops._image_distance_cpu` (the run costs, and a DP that reads the compact costs
of the non-empty lines).

Zero-slab images (see :mod:`bishtorch.ops.slab_dp`): in fidelity mode a test image with no slabs in a
direction costs 0 there (released code); a bank image with no slabs in a direction (undefined in the
released code, which reads out of bounds) costs :data:`~bishtorch.ops.slab_dp.INF_COST` in that
direction, so ``D >= INF_COST`` marks a pair that can never be retrieved.
"""

from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.ops._backend import to_numpy, use_numba
from bishtorch.ops.hausdorff import (
    BIG,
    RowFeatures,
    feature_distance,
    num_levels,
    pairwise_directed_runs,
    range_max_table,
    row_features,
    run_queries,
)
from bishtorch.ops.slab_dp import _check_mode, slab_dp
from bishtorch.structures import Slabs, check_slabs


class ImageDistance(NamedTuple):
    """Image distances, int64 ``[T, M]`` each: ``D = D_h + D_v``."""

    D: Tensor
    D_h: Tensor
    D_v: Tensor


class PreparedSlabs(NamedTuple):
    """Slabs of one direction with the per-line data that pairwise costs reuse.

    Only the non-empty lines (valid slabs) are kept; padding costs are filled in afterwards.

    Attributes:
        slabs: the :class:`~bishtorch.structures.Slabs` ``[N, K]``.
        valid: ``[V]`` int64 flat indices (into ``N*K``) of the non-empty lines, increasing.
        feats: row features of those ``V`` lines.
        table: ``[2*L*W, V]`` int16 range-maximum tables of their distance transforms.
        idx, row: their run look-ups (:func:`~bishtorch.ops.hausdorff.run_queries`), ``row`` in ``[0, V)``.
    """

    slabs: Slabs
    valid: Tensor
    feats: RowFeatures
    table: Tensor
    idx: Tensor
    row: Tensor


def prepare_slabs(slabs: Slabs, backend: str = "auto") -> PreparedSlabs:
    """Precompute features, range-maximum tables and run look-ups of the lines of ``slabs [N, K]``.

    ``backend``: ``"torch"`` (any device), ``"numba"`` (:mod:`bishtorch.ops._image_distance_cpu`; inputs go
    through the CPU) or ``"auto"`` (numba for CPU tensors when it is installed). The same tensors.
    """
    if isinstance(slabs, PreparedSlabs):
        return slabs
    check_slabs("slabs", slabs)
    lines = slabs.line.reshape(-1, slabs.line.shape[-1])  # [N*K, W]
    valid = torch.nonzero(lines[:, 1:-1].any(1)).squeeze(1)
    if use_numba(backend, lines.device):
        return PreparedSlabs(slabs, valid, *_prepare_numba(lines[valid]))
    feats = row_features(lines[valid])  # [V, W]
    idx, row = run_queries(feats)
    return PreparedSlabs(slabs, valid, feats, range_max_table(feats), idx, row)


def _prepare_numba(rows: Tensor) -> tuple[RowFeatures, Tensor, Tensor, Tensor]:
    """``(feats, table, idx, row)`` of the non-empty lines ``rows [V, W]`` by the numba kernels."""
    from bishtorch.ops._image_distance_cpu import line_features, run_counts, run_lookups

    V, W = rows.shape
    L = num_levels(W)
    fg, bg = torch.empty(V, W, dtype=torch.bool), torch.empty(V, W, dtype=torch.bool)
    dt_fg, dt_bg = torch.empty(V, W, dtype=torch.int16), torch.empty(V, W, dtype=torch.int16)
    table = torch.empty(2, L, W, V, dtype=torch.int16)
    line_features(to_numpy(rows.bool()), fg.numpy(), bg.numpy(), dt_fg.numpy(), dt_bg.numpy(), table.numpy())
    counts = torch.empty(V, dtype=torch.int64)
    run_counts(fg.numpy(), bg.numpy(), L, counts.numpy())
    offsets = torch.cat([counts.new_zeros(1), counts.cumsum(0)])
    idx, row = torch.empty(int(offsets[-1]), dtype=torch.int64), torch.empty(int(offsets[-1]), dtype=torch.int64)
    run_lookups(fg.numpy(), bg.numpy(), L, offsets.numpy(), idx.numpy(), row.numpy())
    feats = RowFeatures(fg, bg, dt_fg, dt_bg, counts == 0)                  # no runs = empty line
    device = rows.device
    return (RowFeatures(*(t.to(device) for t in feats)), table.view(2 * L * W, V).to(device), idx.to(device),
            row.to(device))


def _select(p: PreparedSlabs, lo: int, hi: int) -> PreparedSlabs:
    """Images ``lo:hi`` of prepared slabs."""
    K = p.slabs.line.shape[-2]
    a, b = torch.searchsorted(p.valid, torch.tensor([lo * K, hi * K], device=p.valid.device)).tolist()
    keep = (p.row >= a) & (p.row < b)
    feats = RowFeatures(*(x[a:b] for x in p.feats))
    return PreparedSlabs(Slabs(*(x[lo:hi] for x in p.slabs)), p.valid[a:b] - lo * K, feats,
                         p.table[:, a:b], p.idx[keep], p.row[keep] - a)


def _costs_runs(test: PreparedSlabs, bank: PreparedSlabs, max_bytes: int) -> Tensor:
    """``[Vt, Vb]`` int16 costs between the valid lines, by the run-based method."""
    nt, nb = test.table.shape[1], bank.table.shape[1]
    ab = pairwise_directed_runs(bank.table, test.idx, test.row, nt, max_bytes)  # [Vt, Vb]
    ba = pairwise_directed_runs(test.table, bank.idx, bank.row, nb, max_bytes)  # [Vb, Vt]
    return torch.maximum(ab, ba.t())


def _costs_dense(test: PreparedSlabs, bank: PreparedSlabs, max_bytes: int) -> Tensor:
    """``[Vt, Vb]`` costs between the valid lines, by masked maxima over ``W`` (chunked)."""
    fa, fb = test.feats, bank.feats
    P, W = fa.fg.shape
    Q = fb.fg.shape[0]
    step = max(1, max_bytes // max(1, 8 * Q * W))
    out = [feature_distance(RowFeatures(*(x[s:s + step, None] for x in fa)),
                            RowFeatures(*(x[None] for x in fb))) for s in range(0, P, step)]
    return torch.cat(out, 0) if out else torch.zeros(0, Q, dtype=torch.int32, device=fa.fg.device)


def _costs_runs_numba(test: PreparedSlabs, bank: PreparedSlabs) -> Tensor:
    """:func:`_costs_runs` by the numba kernel (CPU)."""
    from bishtorch.ops._image_distance_cpu import run_costs

    out = torch.empty(test.table.shape[1], bank.table.shape[1], dtype=torch.int16)
    run_costs(to_numpy(test.table), to_numpy(test.idx), to_numpy(test.row), to_numpy(bank.table),
              to_numpy(bank.idx), to_numpy(bank.row), out.numpy())
    return out.to(test.table.device)


def _valid_costs(pt: PreparedSlabs, pb: PreparedSlabs, method: str, max_bytes: int, numba: bool = False) -> Tensor:
    """``[Vt, Vb]`` int16 costs between the non-empty lines (``numba``: the CPU kernel of the run method)."""
    if numba and method == "runs":
        return _costs_runs_numba(pt, pb)
    fn = {"runs": _costs_runs, "dense": _costs_dense}[method]
    return fn(pt, pb, max_bytes).to(torch.int16)


def _full_costs(pt: PreparedSlabs, pb: PreparedSlabs, method: str, max_bytes: int) -> Tensor:
    """``[T*Kt, M*Kd]`` int16 costs, :data:`BIG` where a slab is padding."""
    d = _valid_costs(pt, pb, method, max_bytes)  # [Vt, Vb]
    nt, nb = pt.slabs.line.shape[:2].numel(), pb.slabs.line.shape[:2].numel()
    rows = torch.full((d.shape[0], nb), BIG, dtype=torch.int16, device=d.device)
    rows.index_copy_(1, pb.valid, d)
    full = torch.full((nt, nb), BIG, dtype=torch.int16, device=d.device)
    return full.index_copy_(0, pt.valid, rows)


def slab_costs(test: Slabs, bank: Slabs, method: str = "runs", max_bytes: int = 2**31) -> Tensor:
    """Row distances between every test slab and every bank slab of one direction.

    Args:
        test: slabs ``[T, Kt]`` (or :class:`PreparedSlabs`).
        bank: slabs ``[M, Kd]`` (or :class:`PreparedSlabs`), same direction and width.
        method: ``"runs"`` (range-maximum look-ups) or ``"dense"`` (masked maxima over ``W``).
        max_bytes: bound on intermediate memory.

    Returns:
        ``C [T, M, Kt, Kd]`` int32; :data:`~bishtorch.ops.hausdorff.BIG` where either slab is padding.
    """
    pt, pb = prepare_slabs(test), prepare_slabs(bank)
    (T, Kt), (M, Kd) = pt.slabs.start.shape, pb.slabs.start.shape
    c = _full_costs(pt, pb, method, max_bytes)  # [T*Kt, M*Kd]
    return c.view(T, Kt, M, Kd).permute(0, 2, 1, 3).to(torch.int32)


def _chunk_size(T: int, M: int, Kt: int, Kd: int, max_bytes: int) -> int:
    """Bank images per chunk so that the cost blocks and DP buffers of a chunk fit ``max_bytes``."""
    per_image = 24 * T * Kt * Kd  # int16 costs (x2: valid block + full), int32 DP copy and rows
    return max(1, min(M, max_bytes // max(1, per_image)))


def _line_rows(p: PreparedSlabs) -> Tensor:
    """``[N, K]`` int64 position of each slab's line among the non-empty lines ``p.valid``, ``-1`` if empty."""
    N, K = p.slabs.start.shape
    pos = torch.full((N * K,), -1, dtype=torch.int64, device=p.valid.device)
    pos[p.valid] = torch.arange(p.valid.numel(), device=p.valid.device)
    return pos.view(N, K)


def _dp_costs(pt: PreparedSlabs, pb: PreparedSlabs, method: str, max_bytes: int, mode: str,
              backend: str) -> Tensor:
    """``[T, M]`` int64 slab DP costs of one direction (torch over full cost blocks, or the numba kernel)."""
    if not use_numba(backend, pt.valid.device):
        C = _full_costs(pt, pb, method, max_bytes).view(*pt.slabs.start.shape, *pb.slabs.start.shape)
        return slab_dp(C.permute(0, 2, 1, 3), pt.slabs.n[:, None], pb.slabs.n[None, :], mode)
    from bishtorch.ops._image_distance_cpu import slab_dp_lines

    out = torch.empty(pt.slabs.n.shape[0], pb.slabs.n.shape[0], dtype=torch.int64)
    slab_dp_lines(to_numpy(_valid_costs(pt, pb, method, max_bytes, True)), to_numpy(_line_rows(pt)),
                  to_numpy(_line_rows(pb)), to_numpy(pt.slabs.n.long()), to_numpy(pb.slabs.n.long()),
                  mode == "clean", out.numpy())
    return out.to(pt.valid.device)


def image_distance(test_h, test_v, bank_h, bank_v, mode: str = "fidelity", max_bytes: int = 2**31,
                   method: str = "runs", backend: str = "auto") -> ImageDistance:
    """BiSH distances between ``T`` test images and ``M`` bank images, both slab directions.

    Args:
        test_h, test_v: test slabs ``[T, Kt]`` of the horizontal / vertical analysis (Slabs or
            :class:`PreparedSlabs`).
        bank_h, bank_v: bank slabs ``[M, Kd]`` (prepare them once with :func:`prepare_slabs` when the
            same bank is matched repeatedly).
        mode: slab DP mode, ``"fidelity"`` or ``"clean"`` (:mod:`bishtorch.ops.slab_dp`).
        max_bytes: intermediate memory bound; the bank axis is processed in chunks.
        method: slab cost method, ``"runs"`` or ``"dense"`` (identical results).
        backend: ``"torch"`` (any device), ``"numba"`` (the run costs and the slab DP in
            :mod:`bishtorch.ops._image_distance_cpu`; inputs go through the CPU) or ``"auto"`` (numba for CPU
            tensors when it is installed). Identical results.

    Returns:
        :class:`ImageDistance` with ``D, D_h, D_v`` int64 ``[T, M]``.
    """
    _check_mode(mode)
    out = []
    for d, (test, bank) in zip("hv", ((test_h, bank_h), (test_v, bank_v)), strict=True):
        dims: dict = {}
        check_slabs(f"test_{d}", test, dims)
        check_slabs(f"bank_{d}", bank, dims)                   # the same image width
        pt, pb = prepare_slabs(test), prepare_slabs(bank)
        (T, Kt), (M, Kd) = pt.slabs.start.shape, pb.slabs.start.shape
        step = _chunk_size(T, M, Kt, Kd, max_bytes)
        parts = []
        for lo in range(0, M, step):
            part = pb if step >= M else _select(pb, lo, min(M, lo + step))
            parts.append(_dp_costs(pt, part, method, max_bytes, mode, backend))
        out.append(torch.cat(parts, 1) if parts else torch.zeros(T, 0, dtype=torch.int64))
    return ImageDistance(out[0] + out[1], out[0], out[1])
