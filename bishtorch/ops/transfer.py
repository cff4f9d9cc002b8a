"""Pixel mapping and label transfer from a matched dataset label image (bish_spec.md section 8.1).

The released code (``HausdorffImageSimplify::transferLabels``) maps every test pixel through a separable
piecewise-linear warp built from the back-tracked h and v slab pairs, copies the dataset label found there,
and fills dataset background by a spiral search. Two modes:

* ``"fidelity"``: the code's float32 index arithmetic, block order and overwrite rule, and its spiral
  (rings r = 1, 2, ...; angles 0..359 degrees; offsets ``floor(r cos)``, ``floor(r sin)`` in double, cos moves
  the row; the first foreground candidate wins). **Defined behaviour where the code is undefined**: spiral
  candidates outside the image are skipped (the code reads past its buffer or aliases the next row; see
  ``shared/golden/excluded``). A dataset image without foreground leaves the pixel white (the code loops forever).
* ``"clean"``: the exact nearest foreground pixel (Euclidean, ties by the smallest flat index).

Block rule (golden transfer README): for every h pair ``p`` and v pair ``q`` (nested, in list order) the block
key is ``(p.second, q.second)``; blocks are processed in order of first appearance and later blocks overwrite.
That order is lexicographic in (first position of ``b`` in the h list, first position of ``b'`` in the v list),
so the winning block of a pixel is separable: each row takes the covering dataset h-slab that appears last
(by first position) and each column likewise. Hence a row map ``[V, H]`` and a column map ``[V, W]`` are exact.

Pairs are ``[V, P, 2]`` integer tensors (test slab, dataset slab), ``-1`` padded, in the code's order.

Implementations (``backend``): tensor code for any device, and numba kernels (:mod:`bishtorch.ops._transfer_cpu`),
the default for CPU tensors, that walk the search table of each background cell only up to its hit.
"""

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from bishtorch.checks import check_int_arg, check_tensor
from bishtorch.errors import InputError, InputTypeError
from bishtorch.ops._backend import to_numpy, use_numba
from bishtorch.ops.slabs import HV, SlabsHV
from bishtorch.structures import Slabs, check_slabs

MODES = ("fidelity", "clean")


class PixelMap(NamedTuple):
    """Separable test-to-dataset pixel map.

    Attributes:
        rowmap: ``[V, H]`` int64 dataset row of each test row, ``-1`` where no block covers the row.
        colmap: ``[V, W]`` int64 dataset column of each test column, ``-1`` where uncovered.
    """

    rowmap: Tensor
    colmap: Tensor


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")


def pairs_to_tensor(pair_lists: "list[list[tuple[int, int]]]", device=None) -> Tensor:
    """Pack back-tracked pair lists (``slab_dp_backtrack`` output) into a ``-1`` padded ``[V, P, 2]`` tensor."""
    P = max([len(p) for p in pair_lists] + [1])
    out = torch.full((len(pair_lists), P, 2), -1, dtype=torch.long, device=device)
    for v, pl in enumerate(pair_lists):
        if pl:
            out[v, : len(pl)] = torch.as_tensor(pl, dtype=torch.long, device=device).reshape(-1, 2)
    return out


def axis_map(test: Slabs, data: Slabs, pairs: Tensor, size: int) -> Tensor:
    """One axis of the pixel map (rows from h slabs, or columns from v slabs), float32 as in the code.

    For every dataset slab ``b`` hit by a pair, the test range is [min start, max end] over the test slabs
    mapped to ``b``; test index ``i`` in it maps to
    ``floor(f32(f32(i - s) / f32(f32(e - s + 1) / f32(se - ss + 1))) + f32(ss))``. Where ranges overlap (only
    with the degenerate DP's spurious (0, 0) pair) the slab whose first position in ``pairs`` is largest wins.

    Args:
        test: test slabs of one direction, ``[V, Kt]`` fields.
        data: dataset slabs of the same direction, ``[V, Kd]`` fields.
        pairs: ``[V, P, 2]`` (test slab, dataset slab), ``-1`` padded.
        size: image extent along the axis (H for rows, W for columns).

    Returns:
        ``[V, size]`` int64 dataset index, ``-1`` where uncovered.
    """
    device = pairs.device
    if pairs.shape[1] == 0:  # no pairs (a 0-slab image): nothing is covered
        pairs = torch.full((pairs.shape[0], 1, 2), -1, dtype=torch.long, device=device)
    V, P, _ = pairs.shape
    Kd = data.start.shape[-1]
    valid = pairs[..., 0] >= 0  # [V, P]
    a = pairs[..., 0].clamp(min=0)
    b = pairs[..., 1].clamp(min=0)
    t_start = torch.gather(test.start, 1, a)  # [V, P]
    t_end = torch.gather(test.end, 1, a)
    hit = valid[:, :, None] & (b[:, :, None] == torch.arange(Kd, device=device))  # [V, P, Kd]
    big = torch.iinfo(torch.long).max
    rs = torch.where(hit, t_start[:, :, None], big).amin(1)  # [V, Kd]
    re = torch.where(hit, t_end[:, :, None], -1).amax(1)
    pos = torch.arange(P, device=device)[None, :, None].expand(V, P, Kd)
    first = torch.where(hit, pos, big).amin(1)  # [V, Kd]
    used = hit.any(1)  # [V, Kd]
    idx = torch.arange(size, device=device)  # [S]
    cover = used[:, None, :] & (idx[:, None] >= rs[:, None, :]) & (idx[:, None] <= re[:, None, :])  # [V, S, Kd]
    win = torch.where(cover, first[:, None, :], -1).argmax(-1)  # [V, S] (last-axis reductions are the fast ones)
    covered = cover.any(-1)
    # float32 arithmetic of the code
    f = torch.float32
    s = torch.gather(torch.where(used, rs, 0), 1, win).to(f)  # [V, S]
    e = torch.gather(torch.where(used, re, 0), 1, win).to(f)
    ss = torch.gather(data.start.clamp(min=0), 1, win).to(f)
    se = torch.gather(data.end.clamp(min=0), 1, win).to(f)
    stretch = (e - s + 1) / (se - ss + 1)
    mapped = torch.floor((idx.to(f) - s) / stretch + ss).to(torch.long)
    return torch.where(covered, mapped, -1)


def pixel_map(test: SlabsHV, data: SlabsHV, pairs: HV[Tensor], H: int, W: int) -> PixelMap:
    """Row and column maps of the separable warp (bish_spec.md 8.1), batched over views.

    Args:
        test: test slabs, ``[V, Kt]`` fields (v ranges are columns of the test image).
        data: slabs of each view's matched dataset image, ``[V, Kd]`` fields.
        pairs: ``[V, P, 2]`` back-tracked pairs of both directions, ``-1`` padded.
        H, W: image size.

    Returns:
        :class:`PixelMap` with ``rowmap [V, H]`` and ``colmap [V, W]``.
    """
    check_int_arg("H", H, 1)
    check_int_arg("W", W, 1)
    for name, x in (("test", test), ("data", data), ("pairs", pairs)):
        if not (hasattr(x, "h") and hasattr(x, "v")):
            raise InputTypeError(f"{name}: expected a pair with fields h, v (HV / SlabsHV), got {type(x).__name__}")
    for d in ("h", "v"):
        V = {"V": check_slabs(f"test.{d}", getattr(test, d)).n.shape[0]}
        check_slabs(f"data.{d}", getattr(data, d))
        check_tensor(f"pairs.{d}", getattr(pairs, d), ("V", "P", 2), "int", dims=V)
    return PixelMap(axis_map(test.h, data.h, pairs.h, H), axis_map(test.v, data.v, pairs.v, W))


@lru_cache(maxsize=8)
def _offset_table(kind: str, H: int, W: int) -> np.ndarray:
    """Candidate offsets ``[T, 2]`` (d_row, d_col) in search order.

    ``spiral``: the code's rings r = 1..R (R reaches past every pixel of an H x W image), theta = 0..359
    degrees, ``floor(r * cos(theta * pi / 180))`` and the same with sin, in double (libm cos/sin, as the code);
    repeated offsets are dropped after their first occurrence.
    ``nearest``: every offset sorted by (squared length, d_row, d_col), i.e. nearest first, ties by smallest
    flat index of the candidate.
    """
    if kind == "spiral":
        R = int(math.ceil(math.hypot(H, W))) + 2
        cs = np.array([math.cos(float(np.float32(t)) * math.pi / 180.0) for t in range(360)])
        sn = np.array([math.sin(float(np.float32(t)) * math.pi / 180.0) for t in range(360)])
        r = np.arange(1, R + 1, dtype=np.float64)[:, None]
        tab = np.stack([np.floor(r * cs), np.floor(r * sn)], -1).reshape(-1, 2).astype(np.int64)
        # a repeated candidate can never be the first hit: keep first occurrences only (same result, ~5x less work)
        _, first = np.unique(tab, axis=0, return_index=True)
        return tab[np.sort(first)]
    dr, dc = np.meshgrid(np.arange(-(H - 1), H), np.arange(-(W - 1), W), indexing="ij")
    dr, dc = dr.ravel(), dc.ravel()
    d2 = dr * dr + dc * dc
    keep = d2 > 0
    order = np.lexsort((dc[keep], dr[keep], d2[keep]))
    return np.stack([dr[keep][order], dc[keep][order]], -1).astype(np.int64)


def _search_torch(
    lab: Tensor, view: Tensor, ii: Tensor, jj: Tensor, offsets: Tensor, budget: int = 1 << 22
) -> Tensor:
    """Label of the first in-image foreground candidate ``(ii, jj) + offsets[t]`` in table order, for every query.

    Candidates are evaluated in chunks of growing size for the unresolved queries. The foreground mask is
    zero-padded by the largest offset of the current chunk, so a candidate outside the image reads padding (never
    foreground: skipped) and each candidate costs one add and one gather.

    Args:
        lab: ``[V, H, W]`` integer label images, ``-1`` = background.
        view, ii, jj: ``[Q]`` int64 query view, row, column (may lie off the image).
        offsets: ``[T, 2]`` int64 candidate offsets (d_row, d_col) in search order.
        budget: max candidates evaluated at once (memory bound).

    Returns:
        ``[Q]`` int64 labels, ``-1`` where no candidate hits.
    """
    V, H, W = lab.shape
    Q, T = ii.numel(), offsets.shape[0]
    hit_t = torch.full((Q,), -1, dtype=torch.long, device=lab.device)  # table index of the first hit
    todo = torch.arange(Q, device=lab.device)
    # margin for queries off the image (float rounding can map to row H or column W)
    qmargin = 1 + int(torch.clamp(torch.cat([-ii, ii - (H - 1), -jj, jj - (W - 1)]), min=0).max()) if Q else 1
    fg = lab >= 0
    t0, step, pad = 0, 16, -1
    while todo.numel() > 0 and t0 < T:
        S = max(1, min(step, budget // todo.numel()))
        off = offsets[t0 : t0 + S]  # [S, 2]
        need = int(off.abs().max()) + qmargin
        if need > pad:
            pad = min(2 * need, int(offsets.abs().max()) + qmargin)
            Hp, Wp = H + 2 * pad, W + 2 * pad
            flat = torch.nn.functional.pad(fg, (pad, pad, pad, pad)).reshape(-1)  # [V * Hp * Wp]
            base = view * (Hp * Wp) + (ii + pad) * Wp + (jj + pad)  # [Q]
        hit = flat[base[todo, None] + (off[:, 0] * Wp + off[:, 1])[None, :]]  # [q, S]
        k = hit.to(torch.uint8).argmax(1)  # first hit (or 0 where none)
        found = hit.gather(1, k[:, None])[:, 0]
        hit_t[todo[found]] = t0 + k[found]
        todo = todo[~found]
        t0 += off.shape[0]
        step *= 2
    t = hit_t.clamp(min=0)
    r, c = (ii + offsets[t, 0]).clamp(0, H - 1), (jj + offsets[t, 1]).clamp(0, W - 1)
    return torch.where(hit_t >= 0, lab[view, r, c].long(), -1)


def _search_table(mode: str, H: int, W: int, device) -> Tensor:
    """``[T, 2]`` candidate offsets of ``mode``'s background search (spiral or nearest first)."""
    return torch.as_tensor(_offset_table("spiral" if mode == "fidelity" else "nearest", H, W), device=device)


@lru_cache(maxsize=8)
def _search_columns(mode: str, H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """``(d_row, d_col)`` contiguous ``[T]`` columns of :func:`_search_table` (numba kernels)."""
    tab = _search_table(mode, H, W, "cpu").numpy()
    return np.ascontiguousarray(tab[:, 0]), np.ascontiguousarray(tab[:, 1])


def _fill_labels(data_lab: Tensor, view: Tensor, ii: Tensor, jj: Tensor, mode: str, backend: str) -> Tensor:
    """:func:`fill_background` of distinct queries (no deduplication)."""
    _, H, W = data_lab.shape
    if not use_numba(backend, data_lab.device):
        return _search_torch(data_lab, view, ii, jj, _search_table(mode, H, W, data_lab.device))
    from bishtorch.ops._transfer_cpu import first_hit_labels

    out = torch.empty(ii.shape, dtype=torch.long)
    first_hit_labels(to_numpy(data_lab), to_numpy(view.long()), to_numpy(ii.long()), to_numpy(jj.long()),
                     *_search_columns(mode, H, W), out.numpy())
    return out.to(data_lab.device)


def fill_background(
    data_lab: Tensor, view: Tensor, ii: Tensor, jj: Tensor, mode: str = "fidelity", backend: str = "auto"
) -> Tensor:
    """Label of the foreground pixel that replaces dataset background pixel ``(ii, jj)``.

    Args:
        data_lab: ``[V, H, W]`` integer dataset label images, ``-1`` = background.
        view, ii, jj: ``[Q]`` int64 queries (view index, row, column); may lie outside the image.
        mode: ``"fidelity"`` (the code's spiral, out-of-image candidates skipped) or ``"clean"`` (exact nearest
            foreground pixel, ties by smallest flat index).
        backend: ``"torch"`` (chunked tensor search, any device), ``"numba"`` (a per-query loop that stops at the
            hit, :mod:`bishtorch.ops._transfer_cpu`; inputs go through the CPU) or ``"auto"`` (numba for CPU
            tensors when it is installed). All give the same labels.

    Returns:
        ``[Q]`` int64 labels, ``-1`` if the image has no foreground.
    """
    _check_mode(mode)
    V, H, W = data_lab.shape
    if ii.numel() == 0:
        return torch.empty(0, dtype=torch.long, device=data_lab.device)
    # deduplicate queries: many test pixels map to the same dataset pixel
    key = (view * (H + 2 * H) + ii + H) * (W + 2 * W) + jj + W
    uniq, inv = torch.unique(key, return_inverse=True)
    uj = uniq % (3 * W) - W
    rest = uniq // (3 * W)
    ui = rest % (3 * H) - H
    uv = rest // (3 * H)
    return _fill_labels(data_lab, uv, ui, uj, mode, backend)[inv]


def nearest_foreground_labels(data_lab: Tensor) -> Tensor:
    """Exact nearest-foreground filled label images (clean mode), precomputable once per dataset image.

    Args:
        data_lab: ``[*, H, W]`` integer label images, ``-1`` = background.

    Returns:
        ``[*, H, W]`` int64: the label itself on foreground, else the label of the nearest foreground pixel
        (Euclidean, ties by smallest flat index); ``-1`` only for images without foreground.
    """
    H, W = data_lab.shape[-2:]
    lab = data_lab.reshape(-1, H, W).long()
    out = lab.clone()
    v, i, j = torch.nonzero(lab < 0, as_tuple=True)
    out[v, i, j] = fill_background(lab, v, i, j, "clean")
    return out.reshape(data_lab.shape)


def transfer_labels(
    test_sil: Tensor,
    data_lab: Tensor,
    pmap: PixelMap,
    mode: str = "fidelity",
    filled: Tensor | None = None,
    backend: str = "auto",
) -> Tensor:
    """Transfer labels of the matched dataset images to the test foreground pixels.

    Every pixel reads its dataset cell through the separable map (a row copy, then a gather along the columns);
    the distinct background cells hit by test foreground are filled once.

    Args:
        test_sil: ``[V, H, W]`` bool test silhouettes (True = foreground).
        data_lab: ``[V, H, W]`` integer label image of each view's matched dataset image, ``-1`` = background.
        pmap: :class:`PixelMap` from :func:`pixel_map`.
        mode: ``"fidelity"`` or ``"clean"`` (background fill rule, see module docstring).
        filled: optional ``[V, H, W]`` precomputed fill (``nearest_foreground_labels``), clean mode only.
        backend: ``"torch"`` (the tensor code below), ``"numba"`` (one pass over the pixels,
            :mod:`bishtorch.ops._transfer_cpu`; inputs go through the CPU) or ``"auto"`` (numba for CPU tensors
            when it is installed). All give the same labels.

    Returns:
        ``[V, H, W]`` int64 labels: ``>= 0`` transferred label, ``-1`` test background or test foreground not
        covered by any block ("white").
    """
    _check_mode(mode)
    dims: dict = {}
    check_tensor("test_sil", test_sil, ("V", "H", "W"), "bool", dims=dims)
    check_tensor("data_lab", data_lab, ("V", "H", "W"), "int", dims=dims)
    V, H, W = test_sil.shape
    device = test_sil.device
    ii, jj = pmap.rowmap, pmap.colmap  # [V, H], [V, W]
    use_filled = filled is not None and mode == "clean"
    if V == 0:
        return torch.empty(0, H, W, dtype=torch.long, device=device)
    if use_numba(backend, device):
        from bishtorch.ops._transfer_cpu import transfer_pixels

        out = torch.empty(V, H, W, dtype=torch.long)
        lab = to_numpy(data_lab)
        transfer_pixels(to_numpy(test_sil.bool()), lab, to_numpy(filled) if use_filled else lab, use_filled,
                        to_numpy(ii.long()), to_numpy(jj.long()), *_search_columns(mode, *data_lab.shape[1:]),
                        out.numpy())
        return out.to(device)
    # dataset cells: the image plus the background rows / columns past it that float rounding can reach
    Hg, Wg = max(H, int(ii.max()) + 1), max(W, int(jj.max()) + 1)
    grid = data_lab.new_full((V, Hg, Wg), -1)
    grid[:, :H, :W] = data_lab
    rows = (ii.clamp(min=0) + Hg * torch.arange(V, device=device)[:, None]).reshape(-1)
    lab = grid.reshape(V * Hg, Wg).index_select(0, rows).reshape(V, H, Wg)
    lab = lab.gather(2, jj.clamp(min=0)[:, None, :].expand(V, H, W))  # [V, H, W] label of the mapped cell
    write = test_sil & (ii >= 0)[:, :, None] & (jj >= 0)[:, None, :]
    need = write & (lab < 0)  # mapped to background
    if need.any():
        v, i, j = torch.nonzero(need, as_tuple=True)
        key = (v * Hg + ii[v, i]) * Wg + jj[v, j]  # [P] flat cell of each pixel to fill
        cells = torch.zeros(V * Hg * Wg, dtype=torch.bool, device=device)
        cells[key] = True
        cells = torch.nonzero(cells)[:, 0]  # [U] distinct cells, sorted
        cv, cr, cc = cells // (Hg * Wg), cells // Wg % Hg, cells % Wg
        if use_filled:  # in-image cells read the precomputed fill, the others are searched
            inside = (cr < H) & (cc < W)
            fill = torch.empty_like(cells)
            fill[inside] = filled[cv[inside], cr[inside], cc[inside]].long()
            fill[~inside] = _fill_labels(data_lab, cv[~inside], cr[~inside], cc[~inside], mode, backend)
        else:
            fill = _fill_labels(data_lab, cv, cr, cc, mode, backend)
        lab[v, i, j] = fill[torch.searchsorted(cells, key)].to(lab.dtype)
    return lab.masked_fill_(~write, -1).long()
