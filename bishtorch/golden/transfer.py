"""Golden check of the ``transfer`` set: label transfer, penalty map P and weights w against the released C++.

Per case, from the stored slabs and back-tracked pairs: ``result_lab`` must be identical, ``P`` within 1e-3
and ``w`` within 1e-5. When the matching kernels (``bishtorch.ops.slabs``, ``bishtorch.ops.slab_dp``) are
importable, the chain is also run from re-cut slabs and our own DP back-tracking, and must give the same.

In ``clean`` mode the outputs are not expected to equal the C++ (exact nearest fill, w = 1): the check reports
how many cases still agree and ``counts_for_exit`` is False.
"""

from pathlib import Path

import numpy as np
import torch

from bishtorch.golden.common import GoldenSetResult
from bishtorch.ops.confidence import confidence_weights
from bishtorch.ops.transfer import pixel_map, transfer_labels
from bishtorch.structures import Slabs

P_TOL = 1e-3
W_TOL = 1e-5


def slabs_from_npz(d, prefix: str, direction: str, idx=None, device=None) -> Slabs:
    """Golden slab arrays ``<prefix>_<direction>_*`` as :class:`Slabs` (v lines flipped to our convention)."""
    sel = slice(None) if idx is None else idx

    def get(name, dtype=torch.long):
        return torch.as_tensor(np.asarray(d[f"{prefix}_{direction}_{name}"])[sel], device=device).to(dtype)

    line = get("line", torch.bool)
    if direction == "v":
        line = line.flip(-1)  # golden: line[k, j] = G[255 - j, rep]; ours: G[j, rep]
    return Slabs(get("n"), get("start"), get("end"), get("rep"), get("height"), line)


def _try(module: str, name: str):
    try:
        return getattr(__import__(module, fromlist=[name]), name)
    except (ImportError, AttributeError):
        return None


def backtrack_pairs(test: Slabs, data: Slabs, kernel=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Back-tracked pairs ``[V, P, 2]`` and DP costs ``[V]`` per view.

    Uses ``kernel`` (``bishtorch.ops.slab_dp.slab_dp_backtrack``) for the pairs when given, else the private
    fallback; the cost always comes from the fallback recurrence (spec 6.2/6.3, exact integers).
    """
    from bishtorch.ops.confidence import slab_cost_matrix
    from bishtorch.ops.transfer import pairs_to_tensor

    C = slab_cost_matrix(test, data)
    lists, costs = [], []
    for v in range(C.shape[0]):
        m, n = int(test.n[v]), int(data.n[v])
        pl, cost = dp_backtrack_fallback(C[v, :m, :n].tolist(), m, n)
        if kernel is not None:
            pl = [(int(i), int(j)) for i, j in kernel(C[v, :m, :n], m, n)]
        lists.append(pl)
        costs.append(cost)
    return pairs_to_tensor(lists, device=C.device), torch.tensor(costs, device=C.device)


def recut_and_backtrack(test_sil, data_sil, mode: str):
    """Slabs and pairs from our own kernels: ``(test_h, test_v, data_h, data_v, pairs_h, pairs_v, cost_h, cost_v)``.

    Returns None when the slab cutter is not available yet (the DP falls back to the private stand-in).
    """
    cut = _try("bishtorch.ops.slabs", "cut_slabs_hv")
    if cut is None:
        return None
    btk = _try("bishtorch.ops.slab_dp", "slab_dp_backtrack")
    th, tv = cut(test_sil, 10, mode)
    dh, dv = cut(data_sil, 5, mode)
    ph, ch = backtrack_pairs(th, dh, btk)
    pv, cv = backtrack_pairs(tv, dv, btk)
    return th, tv, dh, dv, ph, pv, ch, cv


def run_case_arrays(test_sil, data_lab, th, tv, dh, dv, ph, pv, ch, cv, mode: str):
    """Transfer + confidence for a batch of cases; returns ``(labels, P, w)``."""
    V, H, W = test_sil.shape
    pm = pixel_map(th, tv, dh, dv, ph, pv, H, W)
    lab = transfer_labels(test_sil, data_lab, pm, mode)
    conf = confidence_weights(th, tv, dh, dv, ph, pv, ch, cv, mode)
    return lab, conf.P, conf.w


def check_set(
    set_dir: Path,
    mode: str = "fidelity",
    device: str | torch.device = "cpu",
    chunk: int = 8,
    recut: bool = True,
) -> GoldenSetResult:
    """Check every case of ``transfer.npz`` in ``set_dir``.

    Args:
        set_dir: folder holding ``transfer.npz`` (public or holdout).
        mode: ``"fidelity"`` (must agree exactly) or ``"clean"`` (reported, not counted for the exit code).
        device: torch device for the computation.
        chunk: cases per batched call.
        recut: also run from re-cut slabs and our DP back-tracking (when the slab cutter exists); a case then
            agrees only if both runs agree.
    """
    d = np.load(Path(set_dir) / "transfer.npz")
    n = len(d["test_names"])
    names = d["test_names"]
    ok_cases, worst, details, worst_key = [], "", [], (-1, -1.0)
    recut_ok, recut_n = 0, 0
    kernels = recut and _try("bishtorch.ops.slabs", "cut_slabs_hv") is not None
    for s in range(0, n, chunk):
        idx = np.arange(s, min(n, s + chunk))
        tsil = torch.as_tensor(d["test_sil"][idx], device=device)
        dlab = torch.as_tensor(d["data_lab"][idx], device=device).long()
        th, tv = slabs_from_npz(d, "test", "h", idx, device), slabs_from_npz(d, "test", "v", idx, device)
        dh, dv = slabs_from_npz(d, "data", "h", idx, device), slabs_from_npz(d, "data", "v", idx, device)
        ph = torch.as_tensor(d["pairs_h"][idx], device=device).long()
        pv = torch.as_tensor(d["pairs_v"][idx], device=device).long()
        ch = torch.as_tensor(d["cost_h"][idx], device=device)
        cv = torch.as_tensor(d["cost_v"][idx], device=device)
        lab, P, w = run_case_arrays(tsil, dlab, th, tv, dh, dv, ph, pv, ch, cv, mode)
        ref_lab = torch.as_tensor(d["result_lab"][idx], device=device).long()
        ref_P = torch.as_tensor(d["P"][idx], device=device)
        ref_w = torch.as_tensor(d["w"][idx], device=device)
        for k, i in enumerate(idx):
            nlab = int((lab[k] != ref_lab[k]).sum())
            dP = float((P[k] - ref_P[k]).abs().max())
            dw = float((w[k] - ref_w[k]).abs().max())
            ok = nlab == 0 and dP <= P_TOL and dw <= W_TOL
            ok_cases.append(ok)
            if not ok and (nlab, dP) > worst_key:
                worst_key = (nlab, dP)
                worst = (f"{names[i]} -> {d['data_names'][i]}: {nlab} label px differ, max|dP| {dP:.3g}, "
                         f"max|dw| {dw:.3g}")
        if kernels:
            dsil = dlab >= 0
            rc = recut_and_backtrack(tsil, dsil, mode)
            lab2, P2, w2 = run_case_arrays(tsil, dlab, *rc, mode)
            for k, i in enumerate(idx):
                recut_n += 1
                ok2 = bool((lab2[k] == ref_lab[k]).all() and (P2[k] - ref_P[k]).abs().max() <= P_TOL)
                recut_ok += ok2
                if not ok2:
                    ok_cases[i] = False
                    details.append(f"{names[i]}: differs when run from re-cut slabs + our DP back-tracking")
    if kernels:
        btk = _try("bishtorch.ops.slab_dp", "slab_dp_backtrack")
        details.append(
            f"re-cut slabs + {'slab_dp_backtrack' if btk else 'private DP fallback'}: "
            f"{recut_ok}/{recut_n} cases agree"
        )
    else:
        details.append("checked from the stored slabs and pairs only (no re-cut)")
    return GoldenSetResult("transfer", n, sum(ok_cases), worst, details, counts_for_exit=(mode == "fidelity"))


def dp_backtrack_fallback(C, m: int, n: int) -> tuple[list[tuple[int, int]], int]:
    """Private stand-in for ``bishtorch.ops.slab_dp`` (spec 6.2/6.3, fidelity): ``(pairs, cost)``.

    Pairs in the code's order: from ``(m-1, n-1)`` back to test slab 0 (the walk's own ``(0, 0)`` is not
    listed), then ``(0, 0)``; so ``m = n = 1`` lists ``(0, 0)`` twice.
    """
    C = [[int(C[i][j]) for j in range(n)] for i in range(m)]
    T = [[0] * n for _ in range(m)]
    back = [[(0, 0)] * n for _ in range(m)]
    T[0][0] = C[0][0]
    for i in range(1, m):
        for j in range(n):
            if j == 0:
                T[i][j], back[i][j] = T[i - 1][0] + C[i][0], (i - 1, 0)
            elif j < i:
                up, diag = T[i - 1][j], T[i - 1][j - 1]
                T[i][j], back[i][j] = (
                    (C[i][j] + up, (i - 1, j)) if up <= diag else (C[i][j] + diag, (i - 1, j - 1))
                )
            else:
                T[i][j], back[i][j] = T[i - 1][j - 1] + C[i][j], (i - 1, j - 1)
    i, j = int(m) - 1, int(n) - 1
    pairs = [(i, j)]
    while i > 0:
        i, j = back[i][j]
        if (i, j) != (0, 0):
            pairs.append((i, j))
    pairs.append((0, 0))
    return pairs, T[m - 1][n - 1]


def cut_slabs_fallback(sil: torch.Tensor, K: int) -> tuple[Slabs, Slabs]:
    """Private stand-in for ``cut_slabs_hv`` via the slow ``_reference.slabs.cut_slabs_naive`` (fidelity)."""
    from bishtorch._reference.slabs import cut_slabs_naive

    sil_np = sil.cpu().numpy()
    out = []
    for img in (sil_np, sil_np.transpose(0, 2, 1)):
        V, H, W = img.shape
        st = torch.full((V, K), -1, dtype=torch.long)
        en, rp, hg = st.clone(), st.clone(), st.clone()
        line = torch.zeros(V, K, W, dtype=torch.bool)
        n = torch.zeros(V, dtype=torch.long)
        for v in range(V):
            slabs = cut_slabs_naive(img[v], K)
            n[v] = len(slabs)
            for k, (s, e, r) in enumerate(slabs):
                st[v, k], en[v, k], rp[v, k], hg[v, k] = s, e, r, e - s + 1
                line[v, k] = torch.as_tensor(img[v, r])
                line[v, k, 0] = line[v, k, -1] = False
        out.append(Slabs(*(t.to(sil.device) for t in (n, st, en, rp, hg, line))))
    return out[0], out[1]
