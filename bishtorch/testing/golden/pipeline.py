"""Golden check of the ``pipeline`` set: one test cloud end to end against ``PointcloudLabeler::run``.

Chain per cloud: slabs of the 40 test index images (K_t = 10) and the 80 dataset label images (K_d = 5),
distances ``D`` (compared with ``D_full``), retrieval (arg-min; ties: first in ``data_readdir_rank`` in
fidelity mode, first in name order in clean mode), back-tracking, transfer, P / w, votes in
``matched_order``, arg-max, 1-NN fill (compared with ``labels_voted``) and one smoothing sweep (compared with
``labels_final``). A case agrees when ``labels_voted`` and ``labels_final`` are identical.

Transfer, votes and fusion run through :mod:`bishtorch.pipeline.transfer`, the very functions the segmenter
uses, so this check pins the segmenter's code path, not a copy of it.
"""

from pathlib import Path

import numpy as np
import torch

from bishtorch.ops.image_distance import image_distance
from bishtorch.ops.slabs import SlabsHV, cut_slabs_hv
from bishtorch.ops.smoothing import smooth_labels
from bishtorch.ops.votes import vote_labels
from bishtorch.pipeline.match import argmin_first, select_slabs
from bishtorch.pipeline.transfer import fuse, transfer_and_vote
from bishtorch.testing.golden.common import GoldenSetResult


def run_cloud(d, mode: str = "fidelity", device="cpu", source: str = "chain") -> dict:
    """Run the chain on one cloud's arrays.

    ``source="chain"``: our slabs, distances, retrieval, then :func:`~bishtorch.pipeline.transfer.transfer_and_vote`
    and :func:`~bishtorch.pipeline.transfer.fuse` (the functions the segmenter runs). ``source="stored"``: votes,
    arg-max, 1-NN fill and smoothing from the stored ``transferred`` / ``w`` alone.
    """
    index = torch.as_tensor(d["test_index"], device=device).long()
    data_lab = torch.as_tensor(d["data_lab"], device=device).long()
    pts = torch.as_tensor(d["points"], device=device)
    L = len(d["label_names"])
    order = torch.as_tensor(d["matched_order"], device=device).long()
    if source == "stored":
        labels_t = torch.as_tensor(d["transferred"], device=device).long()
        w = torch.as_tensor(d["w"], device=device)
        lab, votes, voted = vote_labels(pts, index, labels_t, w, L, order, mode)
        fin = smooth_labels(pts, lab, votes.votes, voted, L, mode)
        return {"labels_voted": lab, "labels_final": fin, "notes": ["votes from the stored transferred / w"]}
    th, tv = cut_slabs_hv(index >= 0, 10, mode)
    dh, dv = cut_slabs_hv(data_lab >= 0, 5, mode)
    D = image_distance(th, tv, dh, dv, mode).D
    if mode == "fidelity":
        rank = torch.as_tensor(d["data_readdir_rank"], device=device)
    else:
        rank = torch.as_tensor(np.argsort(np.argsort(d["data_names"], kind="stable")), device=device)
    match = argmin_first(D, rank)                    # ties: first in the given rank
    mh, mv = select_slabs(dh, match), select_slabs(dv, match)
    res = transfer_and_vote(pts, index, SlabsHV(th, tv), SlabsHV(mh, mv), data_lab[match], L, mode, order)
    return {"D": D, "match": match, "transferred": res.transferred, "P": res.P, "w": res.w,
            "labels_voted": res.labels_voted, "labels_final": fuse(pts, res, L, "knn", mode), "notes": []}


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
