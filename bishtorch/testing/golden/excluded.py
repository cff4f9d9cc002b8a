"""Handling check of the ``excluded`` set: inputs on which the released code is undefined (no outputs to compare).

Our defined behaviour (see :mod:`bishtorch.ops.transfer` and :mod:`bishtorch.ops.confidence`):

* spiral candidates outside the image are skipped (the code reads past its buffer or aliases the next row);
* a test slab with ``start = 0`` would make the penalty map write row ``-1``; that row is dropped.

Per pair, in fidelity and clean mode: the chain (slab cutting K_t = 10 / K_d = 5, DP back-tracking, transfer,
P / w) must run without error; every output label must be ``-1`` or a label of the dataset image; labels only
on test foreground; every covered test foreground pixel gets a label (the dataset image has foreground, so the
bounded search always succeeds); P finite, w in (0, 1]. For ``weight_map_write_at_row_-1`` pairs a slab with
``start = 0`` must exist. ``counts_for_exit`` is False.
"""

from pathlib import Path

import numpy as np
import torch

from bishtorch.ops.confidence import confidence_weights
from bishtorch.ops.slabs import HV, SlabsHV
from bishtorch.ops.transfer import pixel_map, transfer_labels
from bishtorch.testing.golden.common import GoldenSetResult
from bishtorch.testing.golden.transfer import recut_and_backtrack


def check_set(set_dir: Path, mode: str = "fidelity", device="cpu") -> GoldenSetResult:
    """Run our transfer on the excluded pairs of ``set_dir/excluded_inputs.npz`` and check the defined handling."""
    d = np.load(Path(set_dir) / "excluded_inputs.npz")
    n = len(d["test_names"])
    tsil = torch.as_tensor(d["test_sil"], device=device)
    dlab = torch.as_tensor(d["data_lab"], device=device).long()
    details, ok_n, worst = [], 0, ""
    th, tv, dh, dv, ph, pv, ch, cv = recut_and_backtrack(tsil, dlab >= 0, mode)
    pm = pixel_map(SlabsHV(th, tv), SlabsHV(dh, dv), HV(ph, pv), *tsil.shape[1:])
    lab = transfer_labels(tsil, dlab, pm, mode)
    conf = confidence_weights(SlabsHV(th, tv), SlabsHV(dh, dv), HV(ph, pv), HV(ch, cv), mode)
    for i in range(n):
        problems = []
        valid = set(torch.unique(dlab[i]).tolist()) | {-1}
        got = set(torch.unique(lab[i]).tolist())
        if not got <= valid:
            problems.append(f"labels {sorted(got - valid)} not in the dataset image")
        if bool((lab[i][~tsil[i]] >= 0).any()):
            problems.append("labels on test background")
        covered = tsil[i] & (pm.rowmap[i][:, None] >= 0) & (pm.colmap[i][None, :] >= 0)
        if bool((lab[i][covered] < 0).any()):
            problems.append(f"{int((lab[i][covered] < 0).sum())} covered pixels unlabelled")
        if not bool(torch.isfinite(conf.P[i]).all()) or not bool(((conf.w[i] > 0) & (conf.w[i] <= 1)).all()):
            problems.append("P / w out of range")
        reason = str(d["reason"][i])
        starts0 = bool((th.start[i, : int(th.n[i])] == 0).any() or (tv.start[i, : int(tv.n[i])] == 0).any())
        if "row_-1" in reason and not starts0:
            problems.append("expected a test slab with start = 0")
        name = f"{d['test_names'][i]} -> {d['data_names'][i]}"
        if problems:
            worst = worst or f"{name}: " + "; ".join(problems)
        else:
            ok_n += 1
        details.append(f"{name} [{reason}]: {'handled' if not problems else '; '.join(problems)}")
    return GoldenSetResult("excluded", n, ok_n, worst, details, counts_for_exit=False)
