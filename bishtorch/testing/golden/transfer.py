"""Golden check of the ``transfer`` set: label transfer, penalty map P and weights w against the released C++.

Per case, from the stored slabs and back-tracked pairs: ``result_lab`` must be identical, ``P`` within 1e-3
and ``w`` within 1e-5. With ``recut`` (default) the chain is also run from our own slab cutting and DP
back-tracking (:func:`bishtorch.pipeline.match.matched_pairs`), and must give the same.

In ``clean`` mode the outputs are not expected to equal the C++ (exact nearest fill, w = 1): the check reports
how many cases still agree and ``counts_for_exit`` is False.
"""

from pathlib import Path

import numpy as np
import torch

from bishtorch.ops.confidence import confidence_weights
from bishtorch.ops.slabs import HV, SlabsHV, cut_slabs_hv
from bishtorch.ops.transfer import pixel_map, transfer_labels
from bishtorch.pipeline.match import matched_pairs
from bishtorch.structures import Slabs
from bishtorch.testing.golden.common import GoldenSetResult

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


def recut_and_backtrack(test_sil, data_sil, mode: str):
    """Slabs and pairs from our own kernels: ``(test_h, test_v, data_h, data_v, pairs_h, pairs_v, cost_h, cost_v)``."""
    th, tv = cut_slabs_hv(test_sil, 10, mode)
    dh, dv = cut_slabs_hv(data_sil, 5, mode)
    ph, ch = matched_pairs(th, dh)
    pv, cv = matched_pairs(tv, dv)
    return th, tv, dh, dv, ph, pv, ch, cv


def run_case_arrays(test_sil, data_lab, th, tv, dh, dv, ph, pv, ch, cv, mode: str):
    """Transfer + confidence for a batch of cases; returns ``(labels, P, w)``."""
    V, H, W = test_sil.shape
    pm = pixel_map(SlabsHV(th, tv), SlabsHV(dh, dv), HV(ph, pv), H, W)
    lab = transfer_labels(test_sil, data_lab, pm, mode)
    conf = confidence_weights(SlabsHV(th, tv), SlabsHV(dh, dv), HV(ph, pv), HV(ch, cv), mode)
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
    kernels = recut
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
        details.append(f"re-cut slabs + slab_dp_backtrack: {recut_ok}/{recut_n} cases agree")
    else:
        details.append("checked from the stored slabs and pairs only (no re-cut)")
    return GoldenSetResult("transfer", n, sum(ok_cases), worst, details, counts_for_exit=(mode == "fidelity"))
