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

Usage (writes ``--out``, a JSON with the accuracies, per-category accuracies and predictions; ``--md``, a
Markdown table of the accuracies without per-model data, for the committed report)::

    python scripts/categorization_gap.py params=pi1 --out outputs/analysis/categorization_gap_pi1.json \
        --run outputs/paper_table2/psb15-pi1-fidelity-knn-released-as_distributed \
        --md experiments/report/categorization_gap.md

``--from-json FILE`` rewrites the Markdown from an earlier ``--out`` without recomputing.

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
from bishtorch.cli.settings import EvalCfg
from bishtorch.config.convert import build
from bishtorch.data.dataset import ObjectDataset, stratified_folds
from bishtorch.eval.protocol import build_view_store, fold_bank
from bishtorch.ops.slab_dp import INF_COST
from bishtorch.pipeline.match import category_scores
from bishtorch.pipeline.render import render_views
from bishtorch.pipeline.segmenter import BishSegmenter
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


def seeded_scores(D: torch.Tensor, valid: torch.Tensor, image_object: torch.Tensor, object_category: torch.Tensor,
                  prototypes: dict[tuple[int, int], list[list[int]]], C: int) -> dict[str, int]:
    """``released K=k seed=s``: the released score against the prototypes of other k-medoids seeds."""
    d = D.to(torch.float64).masked_fill(D >= INF_COST, float("inf")).masked_fill(~valid[:, None], 0.0)
    image_cat = object_category[image_object]
    out = {}
    for (k, seed), protos in prototypes.items():
        idx = torch.nonzero(torch.isin(image_object, torch.tensor([o for ps in protos for o in ps]))).flatten()
        out[f"released K={k} seed={seed}"] = int(category_scores(d[None][:, :, idx], image_cat[idx], C)[0].argmin())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("overrides", nargs="*", help="bishtorch evaluate overrides, e.g. params=pi1")
    ap.add_argument("--out", type=Path, help="output JSON (required unless --from-json)")
    ap.add_argument("--md", type=Path, help="Markdown summary (accuracies only)")
    ap.add_argument("--from-json", type=Path, help="write --md from this earlier --out instead of computing")
    ap.add_argument("--run", type=Path, help="run folder of the same settings: its predictions are checked")
    ap.add_argument("--rep", type=int, default=0, help="repetition (fold seed = protocol.seed + rep)")
    ap.add_argument("--proto-seeds", type=int, nargs="*", default=[],
                    help="further k-medoids seeds: adds 'released K=k seed=s' variants (the spread of the choice)")
    args = ap.parse_args()
    if args.from_json is not None:
        if args.md is None:
            ap.error("--from-json needs --md")
        write_markdown(read_json(args.from_json), args.md)
        return
    if args.out is None:
        ap.error("--out is required")
    cfg = build(EvalCfg, compose("evaluate", args.overrides))
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    dataset = ObjectDataset.from_cfg(cfg.data, progress=True)
    clouds = dataset.clouds(progress=True)
    seg_cfg = cfg.segmenter_cfg()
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
        extra = {(kp, ps): fold_bank(store, fold.train, replace(seg_cfg, bank=replace(
            cfg.bank, k_proto=kp, proto_seed=ps))).prototypes for kp in K_PROTOS for ps in args.proto_seeds
            if ps != cfg.bank.proto_seed}
        every = torch.arange(len(bank.image_object))
        for obj in tqdm(fold.test.tolist(), desc=f"fold {k}", unit="cloud"):
            index = render_views(CloudBatch.from_clouds([clouds[obj]]), cfg.views, cfg.render).index
            test = seg.test_views(index, store.test_h[obj], store.test_v[obj])
            D = seg._distances(test, every, "all")[0]                    # [V, M]
            pred = scores_of_cloud(D, test.valid[0], bank.image_object, bank.object_category, protos, C)
            pred.update(seeded_scores(D, test.valid[0], bank.image_object, bank.object_category, extra, C))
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
    result = {"meta": metadata("cpu"), "overrides": args.overrides, "fold_seed": seed,
              "k_proto_run": cfg.bank.k_proto, "accuracy": acc, "per_category": per_cat,
              "check": check, "wall_s": time.perf_counter() - t0, "clouds": records}
    write_json(args.out, result)
    if args.md is not None:
        write_markdown(result, args.md)
    for v in variants:
        print(f"{v:22s} {acc[v]:6.2f} %")


def write_markdown(result: dict, path: Path) -> None:
    """Accuracy per scoring variant (and per category), generated from a result of :func:`main`."""
    acc, per_cat = result["accuracy"], result["per_category"]
    cats = list(next(iter(per_cat.values())))
    meta, check = result["meta"], result.get("check")
    lines = [
        "# Categorization: the released score against its alternatives",
        "",
        f"Generated by `scripts/categorization_gap.py {' '.join(result['overrides'])}` (fold seed "
        f"{result['fold_seed']}, {len(result['clouds'])} test clouds, commit `{meta['commit'][:12]}`, "
        f"{meta['device_name']}, {result['wall_s']:.0f} s). Every variant scores the same distance matrices "
        "(test views x every training image of the fold); `released K=k`: the released score against k "
        "prototype objects per category (k-medoids, as the runs); `symmetric`: paper eq. 3 / 5; "
        "`symmetric-mean`: eq. 3 with means; `all images`: paper eq. 4; `nearest object`: the category of the "
        "training object with the smallest released score.",
        "",
    ]
    if check:
        lines += [f"Check: `{check['variant']}` gives the run's prediction for {check['same_predictions']} of "
                  f"{check['clouds']} clouds (`{Path(check['run']).name}`).", ""]
    lines += ["| variant | Cat. (%) | " + " | ".join(cats) + " |",
              "| --- | --- | " + " | ".join("---" for _ in cats) + " |"]
    for v, a in acc.items():
        if " seed=" not in v:
            lines.append(f"| {v} | {a:.2f} | " + " | ".join(f"{per_cat[v][c]:.0f}" for c in cats) + " |")
    seeded: dict[str, list[float]] = {}
    for v, a in acc.items():
        if v.startswith("released K=") and " " not in v.removeprefix("released "):
            seeded.setdefault(v, []).append(a)
        elif " seed=" in v:
            seeded.setdefault(v.split(" seed=")[0], []).append(a)
    if any(len(a) > 1 for a in seeded.values()):
        lines += ["", "Spread over k-medoids seeds (the released score; the seed of the runs included):", "",
                  "| prototypes | seeds | mean (%) | std | min | max |", "| --- | --- | --- | --- | --- | --- |"]
        for v, a in seeded.items():
            lines.append(f"| {v.removeprefix('released ')} | {len(a)} | {np.mean(a):.2f} | {np.std(a):.2f} | "
                         f"{min(a):.2f} | {max(a):.2f} |")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
