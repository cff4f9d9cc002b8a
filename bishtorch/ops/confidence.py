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

from bishtorch.ops.hausdorff import row_distance
from bishtorch.structures import Slabs

MODES = ("fidelity", "clean")


class Confidence(NamedTuple):
    """Penalty and weight maps.

    Attributes:
        P: ``[V, H, W]`` float32 summed penalty (h map + v map in rotated coordinates).
        w: ``[V, H, W]`` float32 ``exp(-P^2 / sigma^2)`` (1 where ``P = 0``).
    """

    P: Tensor
    w: Tensor


def slab_cost_matrix(test: Slabs, data: Slabs) -> Tensor:
    """``[V, Kt, Kd]`` int64 row distances between the representative lines (padding entries meaningless)."""
    V, Kt, W = test.line.shape
    Kd = data.line.shape[1]
    a = test.line[:, :, None, :].expand(V, Kt, Kd, W).reshape(-1, W)
    b = data.line[:, None, :, :].expand(V, Kt, Kd, W).reshape(-1, W)
    ok = a.any(-1) & b.any(-1)
    d = torch.zeros(a.shape[0], dtype=torch.long, device=a.device)
    if ok.any():
        d[ok] = row_distance(a[ok], b[ok]).long()
    return d.reshape(V, Kt, Kd)


def _round_half_away(x: Tensor) -> Tensor:
    return torch.sign(x) * torch.floor(torch.abs(x) + 0.5)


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
    device = pairs.device
    f = torch.float32
    V, Kt, W = test.line.shape
    if pairs.shape[1] == 0:  # no pairs (a 0-slab test image): nothing is written
        pairs = torch.full((V, 1, 2), -1, dtype=torch.long, device=device)
    if C is None:
        C = slab_cost_matrix(test, data)
    tline, dline = (test.line.flip(-1), data.line.flip(-1)) if rotated else (test.line, data.line)
    x = torch.arange(W, device=device)
    # winning dataset slab of each test slab: the last pair in list order with that test slab
    P_ = pairs.shape[1]
    valid = pairs[..., 0] >= 0
    a = pairs[..., 0].clamp(min=0)
    hit = valid[:, :, None] & (a[:, :, None] == torch.arange(Kt, device=device))  # [V, P, Kt]
    pos = torch.where(hit, torch.arange(P_, device=device)[None, :, None], -1)
    last = pos.amax(1)  # [V, Kt]
    has = last >= 0
    b = torch.gather(pairs[..., 1].clamp(min=0), 1, last.clamp(min=0))  # [V, Kt]
    Cab = torch.gather(C, 2, b[:, :, None])[..., 0].to(f)  # [V, Kt]
    n_dst = data.n.to(f)
    heights = torch.where(torch.arange(Kt, device=device) < test.n[:, None], test.height, 0).sum(1).to(f)
    c = cost.to(f) / (n_dst * heights)  # [V]
    big = 4 * W
    a0 = torch.where(tline, x, big).amin(-1).to(f)  # [V, Kt]
    na = tline.sum(-1).to(f)
    dl = torch.gather(dline, 1, b[:, :, None].expand(V, Kt, W))  # [V, Kt, W]
    d0 = torch.where(dl, x, big).amin(-1).to(f)
    nd = dl.sum(-1).to(f)
    ratio = nd / na
    xf = x.to(f)
    mapped = _round_half_away(d0[..., None] + ratio[..., None] * (xf - a0[..., None]))  # [V, Kt, W]
    val = (c[:, None] + Cab)[..., None] + torch.abs(xf - mapped)
    val = torch.where(tline & has[..., None], val, torch.zeros((), dtype=f, device=device))
    # place: row r + 1 belongs to test slab k; column x - 1 gets val[x]
    S = W  # square images: the slab axis has the same extent as the lines
    r = torch.arange(S, device=device) + 1  # [S]
    ks = torch.arange(Kt, device=device)
    slab_ok = (ks < test.n[:, None]) & has  # [V, Kt]
    inrow = slab_ok[:, :, None] & (r >= test.start[:, :, None]) & (r <= test.end[:, :, None])  # [V, Kt, S]
    covered = inrow.any(1)
    k_of_row = inrow.to(torch.uint8).argmax(1)  # [V, S]
    rows = torch.gather(val, 1, k_of_row[:, :, None].expand(V, S, W))  # [V, S, W]
    rows = torch.where(covered[..., None], rows, torch.zeros((), dtype=f, device=device))
    out = torch.zeros(V, S, W, dtype=f, device=device)
    out[:, :, : W - 1] = rows[:, :, 1:]
    return out


def confidence_weights(
    test_h: Slabs,
    test_v: Slabs,
    data_h: Slabs,
    data_v: Slabs,
    pairs_h: Tensor,
    pairs_v: Tensor,
    cost_h: Tensor,
    cost_v: Tensor,
    mode: str = "fidelity",
    sigma: float = 150.0,
    H: int | None = None,
) -> Confidence:
    """Confidence maps of the transferred labels, batched over views.

    Args:
        test_h, test_v: test slabs ``[V, Kt]`` fields.
        data_h, data_v: matched dataset slabs ``[V, Kd]`` fields.
        pairs_h, pairs_v: ``[V, P, 2]`` back-tracked pairs (code's order, ``-1`` padded).
        cost_h, cost_v: ``[V]`` DP costs.
        mode: ``"fidelity"`` (the code's map) or ``"clean"`` (``P = 0``, ``w = 1``).
        sigma: scale of ``w = exp(-P^2 / sigma^2)``.
        H: image height (defaults to the line width, i.e. square images).

    Returns:
        :class:`Confidence` with ``P``, ``w`` of shape ``[V, H, W]`` float32.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    V, _, W = test_h.line.shape
    H = W if H is None else H
    if mode == "clean":
        z = torch.zeros(V, H, W, dtype=torch.float32, device=test_h.line.device)
        return Confidence(z, torch.ones_like(z))
    if H != W:
        raise ValueError("fidelity confidence map adds maps in mixed coordinates: needs square images")
    P = penalty_map(test_h, data_h, pairs_h, cost_h, False) + penalty_map(
        test_v, data_v, pairs_v, cost_v, True
    )
    s2 = torch.tensor(sigma, dtype=torch.float32, device=P.device) ** 2
    return Confidence(P, torch.exp(-(P * P) / s2))
