"""Per-pixel confidence of the transferred labels (bish_spec.md section 8.2, ``getPointProbability``).

Fidelity mode reproduces the released code: for each direction and each back-tracked pair ``(a, b)`` (list
order, later pairs overwrite) the rows ``start_a - 1 .. end_a - 1`` get, at column ``x - 1`` for every
foreground column ``x`` of test slab ``a``'s representative line,

    P = T / Hn + C[a][b] + | x - round(dline[0] + (|dline| / |aline|) * (x - aline[0])) |

in float32 (``round`` = half away from zero), with ``T`` the DP cost, ``Hn`` = (number of dataset slabs) x
(sum of test slab heights), ``C`` the row distance of the representative lines, ``aline[0]``/``dline[0]`` the
first foreground column and ``|.|`` the foreground count. The v map is computed the same way in the code's
**rotated** coordinates (rotated column ``j`` = original row ``W-1-j``) and added to the h map without being
transformed back. ``w = exp(-P^2 / sigma^2)``, sigma = 150.

Defined behaviour where the code is undefined: a test slab with ``start = 0`` would write row ``-1`` (before
the buffer); that out-of-image row is dropped (see ``shared/golden/excluded``).

Clean mode: uniform weights ``w = 1`` (``P = 0``).
"""

from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.checks import check_shape, check_tensor
from bishtorch.ops._backend import to_numpy, use_numba
from bishtorch.ops.hausdorff import BIG, RowFeatures, row_features
from bishtorch.ops.slabs import HV, SlabsHV
from bishtorch.structures import Slabs, check_slabs

MODES = ("fidelity", "clean")


class Confidence(NamedTuple):
    """Penalty and weight maps.

    Attributes:
        P: ``[V, H, W]`` float32 summed penalty (h map + v map in rotated coordinates).
        w: ``[V, H, W]`` float32 ``exp(-P^2 / sigma^2)`` (1 where ``P = 0``).
    """

    P: Tensor
    w: Tensor


def slab_cost_matrix(test: Slabs, data: Slabs, backend: str = "auto") -> Tensor:
    """``[V, Kt, Kd]`` int64 row distances between the representative lines (0 where a line is empty).

    Args:
        test, data: slabs ``[V, Kt]`` and ``[V, Kd]`` (one dataset image per test image).
        backend: ``"torch"`` (the dense form of :func:`bishtorch.ops.hausdorff.feature_distance`, each directed
            term ``max_{x in A} DT_B(x)`` taken as ``max_x A(x) * (DT_B(x) + 1) - 1``: a product broadcasts much
            faster than a select on CPU), ``"numba"`` (:mod:`bishtorch.ops._confidence_cpu`) or ``"auto"`` (numba
            for CPU tensors when it is installed). The same distances.
    """
    dims: dict = {}
    check_slabs("test", test, dims)
    check_slabs("data", data, dims)
    check_shape("data.n", data.n, test.n.shape)
    if use_numba(backend, test.line.device):
        from bishtorch.ops._confidence_cpu import slab_costs

        V, Kt, Kd = test.line.shape[0], test.line.shape[1], data.line.shape[1]
        out = torch.empty(V, Kt, Kd, dtype=torch.long)
        slab_costs(to_numpy(test.line.bool()), to_numpy(data.line.bool()), out.numpy())
        return out.to(test.line.device)
    ft = RowFeatures(*(t.unsqueeze(2) for t in row_features(test.line)))  # [V, Kt, 1, W]
    fd = RowFeatures(*(t.unsqueeze(1) for t in row_features(data.line)))  # [V, 1, Kd, W]

    def directed(mask_a: Tensor, dt_b: Tensor) -> Tensor:
        return (mask_a * (dt_b.to(torch.int32) + 1)).amax(-1) - 1

    d = torch.maximum(
        torch.maximum(directed(ft.fg, fd.dt_fg), directed(fd.fg, ft.dt_fg)),
        torch.maximum(directed(ft.bg, fd.dt_bg), directed(fd.bg, ft.dt_bg)),
    )
    d = torch.where(ft.empty | fd.empty, BIG, d)
    ok = test.line.any(-1)[:, :, None] & data.line.any(-1)[:, None, :]
    return torch.where(ok, d, 0).long()


def _round_half_away(x: Tensor) -> Tensor:
    return torch.sign(x) * torch.floor(torch.abs(x) + 0.5)


def penalty_rows(
    test: Slabs, data: Slabs, pairs: Tensor, cost: Tensor, rotated: bool, C: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """The distinct rows of one direction's penalty map and the row each map row copies (fidelity).

    Args: as :func:`penalty_map`.

    Returns:
        ``table [V, Kt + 1, W]`` float32: row ``k`` is what test slab ``k`` writes (already shifted to columns
        ``x - 1``), row ``Kt`` is zeros; ``row_of [V, S]`` int64 index into ``table`` of every map row.
    """
    device = pairs.device
    f = torch.float32
    V, Kt, W = test.line.shape
    if pairs.shape[1] == 0:  # no pairs (a 0-slab test image): nothing is written
        pairs = torch.full((V, 1, 2), -1, dtype=torch.long, device=device)
    if C is None:
        C = slab_cost_matrix(test, data)
    tline, dline = (test.line.flip(-1), data.line.flip(-1)) if rotated else (test.line, data.line)
    x = torch.arange(W, device=device, dtype=torch.int32)  # int32: reductions over int64 are slow on CPU
    ks = torch.arange(Kt, device=device, dtype=torch.int32)
    # winning dataset slab of each test slab: the last pair in list order with that test slab
    P_ = pairs.shape[1]
    hit = (pairs[..., 0] >= 0)[:, :, None] & (pairs[..., :1] == ks)  # [V, P, Kt]
    last = torch.where(hit, torch.arange(P_, device=device)[None, :, None], -1).amax(1)  # [V, Kt]
    b = torch.gather(pairs[..., 1].clamp(min=0), 1, last.clamp(min=0))  # [V, Kt]
    Cab = torch.gather(C, 2, b[:, :, None])[..., 0].to(f)  # [V, Kt]
    heights = torch.where(ks < test.n[:, None], test.height, 0).sum(1).to(f)
    c = cost.to(f) / (data.n.to(f) * heights)  # [V]
    big = 4 * W
    a0 = torch.where(tline, x, big).amin(-1).to(f)  # [V, Kt]
    na = tline.sum(-1).to(f)
    dl = torch.gather(dline, 1, b[:, :, None].expand(V, Kt, W))  # [V, Kt, W]
    d0 = torch.where(dl, x, big).amin(-1).to(f)
    ratio = dl.sum(-1).to(f) / na
    xf = x.to(f)
    mapped = _round_half_away(d0[..., None] + ratio[..., None] * (xf - a0[..., None]))  # [V, Kt, W]
    val = (c[:, None] + Cab)[..., None] + torch.abs(xf - mapped)
    slab_ok = (ks < test.n[:, None]) & (last >= 0)  # [V, Kt]
    table = torch.zeros(V, Kt + 1, W, dtype=f, device=device)
    table[:, :Kt, : W - 1] = torch.where(tline & slab_ok[..., None], val, 0.0)[..., 1:]
    # map row r belongs to the first written test slab k with start_k <= r + 1 <= end_k
    r = torch.arange(1, W + 1, device=device)  # [S]: square images, the slab axis has the lines' extent
    inrow = slab_ok[:, None, :] & (r[:, None] >= test.start[:, None, :]) & (r[:, None] <= test.end[:, None, :])
    row_of = torch.where(inrow, ks, Kt).amin(-1).long()  # [V, S]
    return table, row_of


def _expand_rows(table: Tensor, row_of: Tensor) -> Tensor:
    """``out[v, s] = table[v, row_of[v, s]]``: ``[V, R, W]`` and ``[V, S]`` -> ``[V, S, W]`` by row copies."""
    V, R, W = table.shape
    flat = (row_of + R * torch.arange(V, device=row_of.device)[:, None]).reshape(-1)
    return table.reshape(V * R, W).index_select(0, flat).reshape(V, -1, W)


def penalty_map(
    test: Slabs, data: Slabs, pairs: Tensor, cost: Tensor, rotated: bool, C: Tensor | None = None
) -> Tensor:
    """Penalty map of one direction as the code writes it (fidelity).

    Args:
        test: test slabs, ``[V, Kt]`` fields, ``line [V, Kt, W]`` in our (unflipped) convention.
        data: matched dataset slabs, ``[V, Kd]`` fields.
        pairs: ``[V, P, 2]`` back-tracked (test slab, dataset slab) pairs, ``-1`` padded, in the code's order.
        cost: ``[V]`` DP cost of this direction.
        rotated: True for the v direction: lines are flipped into the code's rotated coordinates.
        C: optional ``[V, Kt, Kd]`` slab cost matrix (computed from the lines when omitted).

    Returns:
        ``[V, S, W]`` float32 map, ``S`` = image extent along the slab axis (``rows = start - 1 .. end - 1``,
        columns ``x - 1``; a row ``-1`` is dropped).
    """
    dims: dict = {}
    check_slabs("test", test, dims)
    check_slabs("data", data, dims)
    check_tensor("pairs", pairs, ("V", "P", 2), "int", dims=dims)
    check_tensor("cost", cost, ("V",), dims=dims)
    if C is not None:
        check_tensor("C", C, ("V", "Kt", "Kd"), dims=dims)
    return _expand_rows(*penalty_rows(test, data, pairs, cost, rotated, C))


def confidence_weights(
    test: SlabsHV,
    data: SlabsHV,
    pairs: HV[Tensor],
    cost: HV[Tensor],
    mode: str = "fidelity",
    sigma: float = 150.0,
    H: int | None = None,
    C: HV[Tensor] | None = None,
) -> Confidence:
    """Confidence maps of the transferred labels, batched over views.

    Args:
        test: test slabs ``[V, Kt]`` fields, both directions.
        data: matched dataset slabs ``[V, Kd]`` fields, both directions.
        pairs: ``[V, P, 2]`` back-tracked pairs of both directions (code's order, ``-1`` padded).
        cost: ``[V]`` DP costs of both directions.
        mode: ``"fidelity"`` (the code's map) or ``"clean"`` (``P = 0``, ``w = 1``).
        sigma: scale of ``w = exp(-P^2 / sigma^2)``.
        H: image height (defaults to the line width, i.e. square images).
        C: optional ``[V, Kt, Kd]`` slab cost matrices of both directions (computed when omitted).

    Returns:
        :class:`Confidence` with ``P``, ``w`` of shape ``[V, H, W]`` float32.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    V, _, W = test.h.line.shape
    H = W if H is None else H
    if mode == "clean":
        z = torch.zeros(V, H, W, dtype=torch.float32, device=test.h.line.device)
        return Confidence(z, torch.ones_like(z))
    if H != W:
        raise ValueError("fidelity confidence map adds maps in mixed coordinates: needs square images")
    Ch, Cv = C if C is not None else (None, None)
    th, rh = penalty_rows(test.h, data.h, pairs.h, cost.h, False, Ch)
    tv, rv = penalty_rows(test.v, data.v, pairs.v, cost.v, True, Cv)
    # map row s is th[rh[s]] + tv[rv[s]]: compute P and w once per run of equal (rh, rv) rows, then copy rows
    R = th.shape[1]
    code = rh * R + rv  # [V, S]
    start = torch.ones_like(code, dtype=torch.bool)
    start[:, 1:] = code[:, 1:] != code[:, :-1]
    vi, si = torch.nonzero(start, as_tuple=True)  # run starts, view-major
    P_runs = th.reshape(-1, W)[vi * R + rh[vi, si]] + tv.reshape(-1, W)[vi * R + rv[vi, si]]  # [U, W]
    s2 = torch.tensor(sigma, dtype=torch.float32, device=P_runs.device) ** 2
    w_runs = torch.exp(-(P_runs * P_runs) / s2)
    run = (start.reshape(-1).cumsum(0) - 1).reshape(1, -1)  # [1, V * S] run of every map row
    return Confidence(*(_expand_rows(x[None], run).reshape(V, H, W) for x in (P_runs, w_runs)))
