"""Slab-mapping dynamic programme of BiSH image matching (bish_spec.md sections 6.2 and 6.3).

For a test image with ``m`` slabs and a bank image with ``n`` slabs (one direction), ``C[i, j]`` is the
row distance between test slab ``i`` and bank slab ``j``. For ``m >= n`` the DP returns the cheapest
monotone surjective map ``f`` with ``f(0) = 0``, ``f(m-1) = n-1``, ``f(i+1) - f(i) in {0, 1}``. The
table (released code)::

    T[0, 0] = C[0, 0];  T[0, j>0] = 0;  T[i, 0] = T[i-1, 0] + C[i, 0]
    T[i, j] = C[i, j] + min(T[i-1, j], T[i-1, j-1])   for 1 <= j < i
    T[i, j] = C[i, j] + T[i-1, j-1]                   for j >= i >= 1 (forced diagonal)

and the cost is ``T[m-1, n-1]``.

Modes:

* ``"fidelity"``: exactly the table above, also for ``m < n`` (cost ``sum_{k=1}^{m-1} C[k, k+n-m]``:
  test slab 0 and bank slabs ``0 .. n-m-1`` cost nothing). Zero slabs: ``m == 0`` (test side) costs
  0 as in the released code; ``n == 0 < m`` (bank side, undefined there) costs :data:`INF_COST`.
* ``"clean"``: ``m < n`` costs :data:`INF_COST` (no surjective map exists), and so does any pair with
  a zero-slab side except ``m == n == 0`` (cost 0).

Costs are int64; :data:`INF_COST` plays the role of ``+inf`` (any value ``>= INF_COST`` means "no
match") and two of them still add without overflow.
"""

import torch
from torch import Tensor

from bishtorch.checks import check_int_arg, check_tensor
from bishtorch.errors import InputError
from bishtorch.ops._backend import to_numpy, use_numba

INF_COST = 1 << 40
"""Integer stand-in for ``+inf`` (larger than any real DP cost, ``<= K_t * (W - 1)``)."""
MODES = ("fidelity", "clean")


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise InputError(f"slab_dp: mode must be one of {MODES}, got {mode!r}")


def slab_dp_table(C: Tensor) -> Tensor:
    """The full DP table of the released code.

    Args:
        C: ``[*, Kt, Kd]`` integer slab costs (entries outside the valid ``m x n`` block are never
            read by a valid cell, so padding values do not matter).

    Returns:
        ``[*, Kt, Kd]`` int64 table ``T`` (computed in int32 for int16/int32 costs).
    """
    return torch.stack(list(_dp_rows(C)), -2).to(torch.int64)


def _dp_rows(C: Tensor):
    """Yield the DP table rows ``T[i] [*, Kd]`` for ``i = 0 .. Kt-1`` (int32 or int64)."""
    C = torch.as_tensor(C)
    small = C.dtype in (torch.int8, torch.int16, torch.int32)
    C = C.to(torch.int32 if small else torch.int64)  # int32 is enough for int16/int32 costs
    Kt, Kd = C.shape[-2:]
    prev = torch.zeros_like(C[..., 0, :])  # T[0, j>0] = 0
    prev[..., 0] = C[..., 0, 0]
    yield prev
    for i in range(1, Kt):
        ci = C[..., i, :]
        row = torch.empty_like(prev)
        row[..., 0] = prev[..., 0] + ci[..., 0]  # first column: cumulative
        a = min(i, Kd)
        if a > 1:  # 1 <= j < i: best of staying on bank slab j or stepping from j-1
            torch.minimum(prev[..., 1:a], prev[..., : a - 1], out=row[..., 1:a])
            row[..., 1:a] += ci[..., 1:a]
        if a < Kd:  # j >= i: forced diagonal
            row[..., a:] = prev[..., a - 1:Kd - 1] + ci[..., a:]
        yield row
        prev = row


def slab_dp(C: Tensor, m, n, mode: str = "fidelity") -> Tensor:
    """Slab-mapping DP cost, vectorised over leading dims.

    Args:
        C: ``[*, Kt, Kd]`` integer slab costs.
        m: ``[*]`` (or scalar) valid test slab counts, ``0 <= m <= Kt``.
        n: ``[*]`` (or scalar) valid bank slab counts, ``0 <= n <= Kd``.
        mode: ``"fidelity"`` or ``"clean"`` (module docstring).

    Returns:
        ``[*]`` int64 costs; :data:`INF_COST` for undefined pairs.

    Example:
        >>> C = torch.tensor([[1, 5], [2, 1], [4, 3]])
        >>> int(slab_dp(C, 3, 2))  # f = (0, 1, 1): 1 + 1 + 3
        5
    """
    _check_mode(mode)
    C = check_tensor("C", C, ("*", "Kt", "Kd"), "int")
    lead = C.shape[:-2]
    m = torch.as_tensor(m, device=C.device).to(torch.int64).expand(lead)
    n = torch.as_tensor(n, device=C.device).to(torch.int64).expand(lead)
    cost = _dp_cost(C.movedim((-2, -1), (0, 1)), m, n)
    inf = torch.full_like(cost, INF_COST)
    if mode == "fidelity":
        cost = torch.where(n == 0, inf, cost)
        return torch.where(m == 0, torch.zeros_like(cost), cost)
    cost = torch.where((m < n) | (m == 0) | (n == 0), inf, cost)
    return torch.where((m == 0) & (n == 0), torch.zeros_like(cost), cost)


def _dp_cost(Cp: Tensor, m: Tensor, n: Tensor) -> Tensor:
    """``T[m-1, n-1]`` per item from costs laid out ``Cp [Kt, Kd, *]`` (each ``Cp[i, j]`` a contiguous
    block over the items, so every step is one long elementwise op). Returns int64 ``[*]``."""
    small = Cp.dtype in (torch.int8, torch.int16, torch.int32)
    Cp = torch.empty(Cp.shape, dtype=torch.int32 if small else torch.int64, device=Cp.device).copy_(Cp)
    Kt, Kd = Cp.shape[:2]
    prev = [Cp[0, 0]] + [torch.zeros_like(Cp[0, 0]) for _ in range(1, Kd)]  # T[0, j>0] = 0
    last = list(prev)  # T[m-1, j]
    for i in range(1, Kt):
        row = [prev[0] + Cp[i, 0]]  # first column: cumulative
        for j in range(1, Kd):
            best = torch.minimum(prev[j], prev[j - 1]) if j < i else prev[j - 1]  # diagonal for j >= i
            row.append(best + Cp[i, j])
        hit = m - 1 == i
        last = [torch.where(hit, r, t) for r, t in zip(row, last, strict=True)]
        prev = row
    stacked = torch.stack(last, 0)  # [Kd, *]
    return stacked.gather(0, (n - 1).clamp(min=0).unsqueeze(0)).squeeze(0).to(torch.int64)


def slab_dp_backtrack(C: Tensor, m: int, n: int) -> list[tuple[int, int]]:
    """Back-tracked slab pairs of one DP, in the released code's order (fidelity).

    The walk starts at ``(m-1, n-1)``; from ``(i, j)`` with ``i >= 1`` it steps to ``(i-1, 0)`` on the
    first column, along the diagonal for ``j >= i``, else to ``(i-1, j)`` when
    ``T[i-1, j] <= T[i-1, j-1]`` (ties keep the bank slab) and to ``(i-1, j-1)`` otherwise. Every
    visited cell is listed except a final ``(0, 0)`` reached by a step; the walk stops after listing
    a row-0 cell. An extra ``(0, 0)`` is always appended, so ``m = n = 1`` gives ``[(0,0), (0,0)]``
    and ``m < n`` ends ``..., (1, 1+n-m), (0, n-m), (0, 0)``.

    Args:
        C: ``[Kt, Kd]`` slab costs of one pair.
        m, n: valid slab counts.

    Returns:
        list of ``(test slab, bank slab)``; empty when ``m == 0`` or ``n == 0``.
    """
    dims: dict = {}
    C = check_tensor("C", C, ("Kt", "Kd"), "int", dims=dims)
    check_int_arg("m", m, 0)
    check_int_arg("n", n, 0)
    if m > dims["Kt"] or n > dims["Kd"]:
        raise InputError(f"m, n: expected at most the table's [Kt={dims['Kt']}, Kd={dims['Kd']}], got {m}, {n}")
    pairs = slab_dp_backtrack_batch(C[None], m, n)[0].tolist()
    return [(i, j) for i, j in pairs if i >= 0]


def slab_dp_backtrack_batch(C: Tensor, m, n, backend: str = "auto") -> Tensor:
    """:func:`slab_dp_backtrack` for a batch of DPs, all walks stepped together (``Kt`` tensor steps).

    Args:
        C: ``[*, Kt, Kd]`` integer slab costs.
        m, n: ``[*]`` (or scalar) valid slab counts.
        backend: ``"torch"`` (the tensor walk, any device), ``"numba"`` (one DP at a time,
            :mod:`bishtorch.ops._slab_dp_cpu`; inputs go through the CPU) or ``"auto"`` (numba for CPU tensors
            when it is installed). The same pairs.

    Returns:
        ``[*, P, 2]`` int64 pairs (test slab, bank slab) in the code's order, ``-1`` padded; ``P`` is the
        longest list (at least 1).
    """
    C = torch.as_tensor(C)
    lead, (Kt, Kd) = C.shape[:-2], C.shape[-2:]
    device = C.device
    m = torch.as_tensor(m, device=device).to(torch.int64).expand(lead).reshape(-1)
    n = torch.as_tensor(n, device=device).to(torch.int64).expand(lead).reshape(-1)
    if Kt == 0 or Kd == 0:  # no slabs at all: every list is empty
        return torch.full((*lead, 1, 2), -1, dtype=torch.int64, device=device)
    if use_numba(backend, device):
        from bishtorch.ops._slab_dp_cpu import backtrack_batch

        out = torch.full((m.shape[0], Kt + 1, 2), -1, dtype=torch.int64)
        P = max(1, backtrack_batch(to_numpy(C.reshape(-1, Kt, Kd)), to_numpy(m), to_numpy(n), out.numpy()))
        return out[:, :P].reshape(*lead, P, 2).to(device)
    T = slab_dp_table(C).reshape(-1, Kt * Kd)  # [B, Kt * Kd]
    out = torch.full((T.shape[0], Kt + 1, 2), -1, dtype=torch.int64, device=device)
    i, j = m - 1, n - 1
    active = (m > 0) & (n > 0)
    origin = torch.zeros(2, dtype=torch.int64, device=device)
    for s in range(Kt):  # one listed cell per step; i drops by one every step
        out[:, s] = torch.where(active[:, None], torch.stack([i, j], -1), out[:, s])
        up = (i - 1).clamp(min=0) * Kd
        stay = T.gather(1, (up + j.clamp(min=0))[:, None]) <= T.gather(1, (up + (j - 1).clamp(min=0))[:, None])
        diag = (j > 0) & ((j >= i) | ~stay[:, 0])
        i, j = i - 1, j - diag.to(torch.int64)
        done = active & ((i < 0) | ((i == 0) & (j == 0)))  # listed a row-0 cell, or stepped onto (0, 0)
        out[:, s + 1] = torch.where(done[:, None], origin, out[:, s + 1])
        active &= ~done
    P = max(1, int((out[..., 0] >= 0).sum(1).max())) if out.shape[0] else 1
    return out[:, :P].reshape(*lead, P, 2)
