"""Where BiSH-PA's categorization loses accuracy: the released score against alternatives on the same folds.

For every test cloud of one cross-validation repetition this computes the BiSH distances of its test views to
*every* image of its fold's bank once, then scores the categories in several ways from that one matrix:

- ``released K=k``: the released code's score against ``k`` prototype objects per category (k-medoids on the
  fold's object distances, as the evaluation does; ``K=2`` is the paper's setting and must reproduce the run's
  predictions exactly, which the script checks when ``--run`` is given);
- ``symmetric K=k``: paper eq. 3 / 5 (min of the two directed sums) against the same prototypes;
- ``symmetric-mean K=k``: eq. 3 with each directed sum replaced by its mean, so both terms weigh alike;
- ``all images``: paper eq. 4, the released score against every training image of the category;
- ``nearest object``: the category of the single training object with the smallest released score.

Usage (writes ``--out``, a JSON with the accuracies, per-category accuracies and predictions)::

    python scripts/categorization_gap.py params=pi1 --out outputs/analysis/categorization_gap_pi1.json \
        --run outputs/paper_table2/psb15-pi1-fidelity-knn-released-as_distributed

Overrides (``key=value``) are those of ``bishtorch evaluate`` (``configs/evaluate.yaml``).
"""

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from bishtorch.cli.hydra_compose import compose
from bishtorch.config.convert import build
from bishtorch.config.schema import EvalCfg
from bishtorch.data.dataset import ObjectDataset, stratified_folds
from bishtorch.eval.protocol import build_view_store, fold_bank
from bishtorch.ops.slab_dp import INF_COST
from bishtorch.pipeline.match import category_scores
from bishtorch.pipeline.render import render_views
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.provenance import metadata, read_json, write_json
from bishtorch.structures import CloudBatch

K_PROTOS = (1, 2, 3, 5)


def _symmetric_mean(D: torch.Tensor, cat: torch.Tensor, C: int) -> torch.Tensor:
    """``[C]`` eq. 3 with means: min(mean_t min_s D, mean_s min_t D) over the images ``s`` of each category.

    ``D``: ``[V, P]`` float64 with ``inf`` for pairs that never match; views without a finite entry and images
    that no view matches are left out of the means.
    """
    out = torch.full((C,), float("inf"), dtype=torch.float64)
    for c in range(C):
        d = D[:, cat == c]
        if d.numel() == 0:
            continue
        rows, cols = d.amin(1), d.amin(0)
        rows, cols = rows[torch.isfinite(rows)], cols[torch.isfinite(cols)]
        if rows.numel() and cols.numel():
            out[c] = min(rows.mean(), cols.mean())
    return out


def scores_of_cloud(D: torch.Tensor, valid: torch.Tensor, image_object: torch.Tensor, object_category: torch.Tensor,
                    prototypes: dict[int, list[list[int]]], C: int) -> dict[str, int]:
    """Predicted category index of one cloud under each scoring variant.

    Args:
        D: ``[V, M]`` distances of the cloud's test views to every bank image (``INF_COST`` = never matches).
        valid: ``[V]`` views that show the cloud.
        image_object, object_category: the bank's ``[M]`` image -> object and ``[O]`` object -> category.
        prototypes: per K, the prototype objects of each category.
    """
    d = D.to(torch.float64).masked_fill(D >= INF_COST, float("inf"))
    released = d.masked_fill(~valid[:, None], 0.0)                   # unused views add nothing (released code)
    image_cat = object_category[image_object]
    out = {}
    for k, protos in prototypes.items():
        sel = torch.isin(image_object, torch.tensor([o for ps in protos for o in ps], dtype=torch.long))
        idx = torch.nonzero(sel).flatten()
        out[f"released K={k}"] = int(category_scores(released[None][:, :, idx], image_cat[idx], C)[0].argmin())
        out[f"symmetric K={k}"] = int(category_scores(d[None][:, :, idx], image_cat[idx], C,
                                                      "symmetric")[0].argmin())
        out[f"symmetric-mean K={k}"] = int(_symmetric_mean(d[:, idx], image_cat[idx], C).argmin())
    out["all images"] = int(category_scores(released[None], image_cat, C)[0].argmin())
    O = len(object_category)
    per_obj = torch.full((O,), float("inf"), dtype=torch.float64)
    for o in torch.unique(image_object).tolist():
        per_obj[o] = released[:, image_object == o].amin(1).sum()
    out["nearest object"] = int(object_category[int(per_obj.argmin())])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("overrides", nargs="*", help="bishtorch evaluate overrides, e.g. params=pi1")
    ap.add_argument("--out", required=True, type=Path, help="output JSON")
    ap.add_argument("--run", type=Path, help="run folder of the same settings: its predictions are checked")
    ap.add_argument("--rep", type=int, default=0, help="repetition (fold seed = protocol.seed + rep)")
    args = ap.parse_args()
    cfg = build(EvalCfg, compose("evaluate", args.overrides))
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    dataset = ObjectDataset.from_cfg(cfg.data, progress=True)
    clouds = dataset.clouds(progress=True)
    seg_cfg = SegmenterCfg(cfg.views, cfg.render, cfg.bank, cfg.bish)
    store = build_view_store(clouds, seg_cfg, cfg.protocol.batch_clouds, progress=True)
    cats = store.bank.categories
    C = len(cats)
    seed = cfg.protocol.seed + args.rep
    records = []
    for k, fold in enumerate(stratified_folds(dataset.object_categories, cfg.protocol.folds, seed)):
        banks = {kp: fold_bank(store, fold.train, replace(seg_cfg, bank=replace(cfg.bank, k_proto=kp)))
                 for kp in K_PROTOS}
        bank = banks[cfg.bank.k_proto]
        seg = BishSegmenter(bank, seg_cfg)
        protos = {kp: b.prototypes for kp, b in banks.items()}
        every = torch.arange(len(bank.image_object))
        for obj in tqdm(fold.test.tolist(), desc=f"fold {k}", unit="cloud"):
            index = render_views(CloudBatch.from_clouds([clouds[obj]]), cfg.views, cfg.render).index
            test = seg.test_views(index, store.test_h[obj], store.test_v[obj])
            D = seg._distances(test, every, "all")[0]                    # [V, M]
            pred = scores_of_cloud(D, test.valid[0], bank.image_object, bank.object_category, protos, C)
            records.append({"name": dataset.names[obj], "category": clouds[obj].category, "fold": k,
                            "predicted": {v: cats[c] for v, c in pred.items()}})
    variants = list(records[0]["predicted"])
    acc = {v: 100.0 * np.mean([r["predicted"][v] == r["category"] for r in records]) for v in variants}
    per_cat = {v: {c: 100.0 * np.mean([r["predicted"][v] == c for r in records if r["category"] == c])
                   for c in cats} for v in variants}
    check = None
    if args.run is not None:
        run_pred = {}
        for f in sorted((args.run / "folds").glob(f"r{args.rep:02d}_f*.json")):
            run_pred.update({c["name"]: c["predicted"] for c in read_json(f)["clouds"]})
        ref = f"released K={cfg.bank.k_proto}"
        same = sum(run_pred.get(r["name"]) == r["predicted"][ref] for r in records)
        check = {"run": str(args.run), "variant": ref, "same_predictions": same, "clouds": len(records)}
        print(f"check against {args.run}: {same}/{len(records)} predictions equal ({ref})")
    write_json(args.out, {"meta": metadata("cpu"), "overrides": args.overrides, "fold_seed": seed,
                          "k_proto_run": cfg.bank.k_proto, "accuracy": acc, "per_category": per_cat,
                          "check": check, "wall_s": time.perf_counter() - t0, "clouds": records})
    for v in variants:
        print(f"{v:22s} {acc[v]:6.2f} %")


if __name__ == "__main__":
    main()
