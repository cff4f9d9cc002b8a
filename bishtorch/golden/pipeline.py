"""Golden check of the ``pipeline`` set: one test cloud end to end against ``PointcloudLabeler::run``.

Chain per cloud: slabs of the 40 test index images (K_t = 10) and the 80 dataset label images (K_d = 5),
distances ``D`` (compared with ``D_full``), retrieval (arg-min; ties: first in ``data_readdir_rank`` in
fidelity mode, first in name order in clean mode), back-tracking, transfer, P / w, votes in
``matched_order``, arg-max, 1-NN fill (compared with ``labels_voted``) and one smoothing sweep (compared with
``labels_final``). A case agrees when ``labels_voted`` and ``labels_final`` are identical.

Each stage uses the project's kernel when it is importable (``ops.slabs.cut_slabs_hv``,
``ops.image_distance.image_distance``, ``ops.slab_dp.slab_dp_backtrack``) and otherwise a stand-in: the stored
``D_full`` for the distances, the private DP fallback of :mod:`bishtorch.golden.transfer` for back-tracking.
Which one ran is listed in the result details. Without a slab cutter, the stored ``transferred`` and ``w``
feed the votes (only votes, arg-max, fill and smoothing are then checked).
"""

from pathlib import Path

import numpy as np
import torch

from bishtorch.golden.common import GoldenSetResult
from bishtorch.golden.transfer import _try, backtrack_pairs
from bishtorch.ops.confidence import confidence_weights
from bishtorch.ops.smoothing import smooth_labels
from bishtorch.ops.transfer import pixel_map, transfer_labels
from bishtorch.ops.votes import vote_labels
from bishtorch.structures import Slabs


def retrieve(D: torch.Tensor, rank: torch.Tensor | None = None) -> torch.Tensor:
    """``[V]`` arg-min over ``D [V, M]``; ties to the smallest ``rank [M]`` (default: smallest index)."""
    M = D.shape[1]
    r = torch.arange(M, device=D.device) if rank is None else rank.to(D.device).long()
    return (D.long() * M + r[None, :]).argmin(1)


def _select(s: Slabs, idx: torch.Tensor) -> Slabs:
    return Slabs(*(t[idx] for t in s))


def run_cloud(d, mode: str = "fidelity", device="cpu", source: str = "chain") -> dict:
    """Run the chain on one cloud's arrays; returns the outputs and which stages used stand-ins.

    ``source="stored"`` skips slabs, retrieval and transfer and feeds the stored ``transferred`` / ``w`` to the
    votes (checks votes, arg-max, 1-NN fill and smoothing alone).
    """
    notes = []
    index = torch.as_tensor(d["test_index"], device=device).long()
    data_lab = torch.as_tensor(d["data_lab"], device=device).long()
    pts = torch.as_tensor(d["points"], device=device)
    L = len(d["label_names"])
    order = torch.as_tensor(d["matched_order"], device=device).long()
    cut = _try("bishtorch.ops.slabs", "cut_slabs_hv")
    imdist = _try("bishtorch.ops.image_distance", "image_distance")
    btk = _try("bishtorch.ops.slab_dp", "slab_dp_backtrack")
    out = {}
    if cut is None or source == "stored":
        notes.append("votes from the stored transferred / w" + (" (no slab cutter)" if cut is None else ""))
        labels_t = torch.as_tensor(d["transferred"], device=device).long()
        w = torch.as_tensor(d["w"], device=device)
    else:
        tsil, dsil = index >= 0, data_lab >= 0
        th, tv = cut(tsil, 10, mode)
        dh, dv = cut(dsil, 5, mode)
        if imdist is not None:
            dist = imdist(th, tv, dh, dv, mode)
            D, D_h, D_v = dist.D, dist.D_h, dist.D_v
            out["D"] = D
        else:
            notes.append("no image_distance: retrieval from the stored D_full")
            D = torch.as_tensor(d["D_full"], device=device)
            D_h = D_v = None
        rank = torch.as_tensor(d["data_readdir_rank"], device=device) if mode == "fidelity" else None
        if mode != "fidelity":
            rank = torch.as_tensor(np.argsort(np.argsort(d["data_names"], kind="stable")), device=device)
        match = retrieve(D, rank)
        out["match"] = match
        mh, mv = _select(dh, match), _select(dv, match)
        if btk is None:
            notes.append("no slab_dp: private DP fallback")
        ph, cost_h = backtrack_pairs(th, mh, btk)
        pv, cost_v = backtrack_pairs(tv, mv, btk)
        if D_h is not None:
            ar = torch.arange(index.shape[0], device=device)
            cost_h, cost_v = D_h[ar, match], D_v[ar, match]
        H, W = index.shape[1:]
        pm = pixel_map(th, tv, mh, mv, ph, pv, H, W)
        labels_t = transfer_labels(tsil, data_lab[match], pm, mode)
        conf = confidence_weights(th, tv, mh, mv, ph, pv, cost_h, cost_v, mode)
        w = conf.w
        out.update(transferred=labels_t, P=conf.P, w=w)
    lab, votes, voted = vote_labels(pts, index, labels_t, w, L, order, mode)
    fin = smooth_labels(pts, lab, votes.votes, voted, L, mode)
    out.update(labels_voted=lab, labels_final=fin, notes=notes)
    return out


def check_set(set_dir: Path, mode: str = "fidelity", device="cpu", source: str = "chain") -> GoldenSetResult:
    """Check every ``<Category>_<id>.npz`` cloud in ``set_dir``.

    Args:
        set_dir: folder with the cloud files.
        mode: ``"fidelity"`` (counts for the exit code) or ``"clean"`` (reported only).
        device: torch device.
        source: ``"chain"`` (full chain from the index images) or ``"stored"`` (votes from the stored maps).
    """
    files = sorted(Path(set_dir).glob("*.npz"))
    agree, worst, details, worst_n = 0, "", [], -1
    notes_seen = []
    for f in files:
        d = np.load(f)
        r = run_cloud(d, mode, device, source)
        nv = int((r["labels_voted"].cpu().numpy() != d["labels_voted"]).sum())
        nf = int((r["labels_final"].cpu().numpy() != d["labels_final"]).sum())
        line = f"{f.stem}: labels_voted {nv} differ, labels_final {nf} differ"
        if "D" in r:
            line += f", D {int((r['D'].cpu().numpy() != d['D_full']).sum())} entries differ"
        if "match" in r:
            line += f", match {int((r['match'].cpu().numpy() != d['match_idx']).sum())} views differ"
        if "transferred" in r:
            line += (
                f", transferred {int((r['transferred'].cpu().numpy() != d['transferred']).sum())} px differ"
            )
            line += f", max|dP| {float(np.abs(r['P'].cpu().numpy() - d['P']).max()):.3g}"
        details.append(line)
        notes_seen += [n for n in r["notes"] if n not in notes_seen]
        ok = nv == 0 and nf == 0
        agree += ok
        if not ok and nv + nf > worst_n:
            worst_n, worst = nv + nf, line
    details += notes_seen
    return GoldenSetResult(
        "pipeline", len(files), agree, worst, details, counts_for_exit=(mode == "fidelity")
    )
