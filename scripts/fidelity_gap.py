"""Issue 17, "the fidelity gap": why fidelity mode at Pi1 (69.00 / 86.29 % on our 15 PSB categories, fold seed 0)
is below the paper's 71.42 / 90.38 %, tested as explanations (no setting is chosen by these numbers).

``run NAME [overrides]``: one cross-validated evaluation (4 folds, ``protocol.seed``) whose per-cloud records keep
what the hypotheses need: the released categorization score of every category in the bank (so the accuracy of any
subset of the categories follows exactly: a category's prototypes depend only on its own training objects) and the
segmentation with the true category (equal to the run's segmentation whenever the cloud is categorized right, the
only case the paper's segmentation accuracy counts). The view store is the one of ``scripts/selection.py``
(cached in ``$BISHTORCH_CACHE/stores``). Folds: stratified k-fold with ``protocol.seed`` within our 15 categories
(``configs/data/psb15.yaml``; the same folds as ``bishtorch evaluate data=psb15``) and, separately, within the
other categories, so that a run on all 19 restricted to our 15 is the psb15 run. ``--only-ours`` keeps our 15
categories of the data (with ``data=psb`` the 19-category store serves); ``--per-category 19 --subset-seed S``
keeps a random 19 models of each category (the dropped ones are neither tested nor in any bank) and folds those
(``--keep-folds``: keeps each kept model in its fold of the full run instead, so only the dropped models differ).
One JSON line per test cloud in ``<out>/<NAME>/records.jsonl``; a rerun skips the clouds already there.

``near-check``: the smallest camera depth of any surfel centre over all views (the fidelity near plane, 0.1 m,
clips nothing when it is larger).

``summary``: the aggregates of every run folder as JSON (``--json``): per run and category the accuracies; on a
19-category run the 15-category choices (ours, ours with one category swapped for one outside, every 15 of 19);
19-model subsets, exact (``run --per-category 19``) and approximate (the baseline's records re-aggregated over
random 19-of-20 test subsets, banks unchanged).

    export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1 BISHTORCH_CACHE=/work/cache
    nice -n 19 python scripts/fidelity_gap.py run psb19 data=psb --out outputs/fidelity_gap
    nice -n 19 python scripts/fidelity_gap.py run sub19-s1 data=psb --only-ours --per-category 19 --subset-seed 1 \\
        --out outputs/fidelity_gap
    nice -n 19 python scripts/fidelity_gap.py run radius0.75 data.surfels.radius_m=0.0075 --out outputs/fidelity_gap
    nice -n 19 python scripts/fidelity_gap.py run near0.25 render.near=0.25 --out outputs/fidelity_gap
    python scripts/fidelity_gap.py summary outputs/fidelity_gap --json experiments/fidelity_gap/results.json

Overrides (``key=value``) are those of ``bishtorch evaluate`` (``configs/evaluate.yaml``: psb15, Pi1, fidelity).
"""

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from bishtorch.cli.hydra_compose import compose
from bishtorch.cli.settings import EvalCfg
from bishtorch.config.convert import build
from bishtorch.data.dataset import ObjectDataset, stratified_folds
from bishtorch.eval.protocol import fold_bank
from bishtorch.pipeline.render import render_views
from bishtorch.pipeline.segmenter import BishSegmenter
from bishtorch.pipeline.views import camera_distance, camera_poses, cloud_frame, invert_rigid, view_rotations
from bishtorch.provenance import metadata, write_json
from bishtorch.structures import CloudBatch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from selection import cached_store  # noqa: E402  (the same cached view stores)

PAPER = {"cat_acc": 71.42, "seg_acc": 90.38}


def ours() -> list[str]:
    return list(compose("evaluate", ["data=psb15"])["data"]["categories"])


def fold_of_objects(categories: list[str], keep: np.ndarray, groups: list[list[str]], k: int, seed: int
                    ) -> np.ndarray:
    """Test fold of each object (``-1``: not kept): stratified k-fold with ``seed`` within each group of categories
    over the kept objects."""
    out = np.full(len(categories), -1)
    for g in groups:
        idx = np.array([i for i in keep if categories[i] in g], dtype=int)
        if len(idx):
            for f, fold in enumerate(stratified_folds([categories[i] for i in idx], k, seed)):
                out[idx[fold.test]] = f
    return out


def kept_objects(categories: list[str], per_category: int | None, seed: int) -> np.ndarray:
    """All objects, or a random ``per_category`` of each category (``seed``)."""
    if per_category is None:
        return np.arange(len(categories))
    rng = np.random.default_rng(seed)
    keep = []
    for c in sorted(set(categories)):
        idx = [i for i, x in enumerate(categories) if x == c]
        keep += rng.choice(idx, size=min(per_category, len(idx)), replace=False).tolist()
    return np.sort(np.array(keep))


def _records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line] if path.is_file() else []


def run(args) -> None:
    cfg = build(EvalCfg, compose("evaluate", args.overrides))
    torch.set_num_threads(1)
    out = Path(args.out) / args.name
    out.mkdir(parents=True, exist_ok=True)
    dataset = ObjectDataset.from_cfg(cfg.data, progress=True)
    cats = dataset.object_categories
    keep = kept_objects(cats, args.per_category, args.subset_seed)
    mine = ours()
    if args.only_ours:
        keep = np.array([i for i in keep if cats[i] in mine], dtype=int)
    groups = [mine, sorted(set(cats) - set(mine))]
    if args.keep_folds:                       # the folds of all objects, the dropped ones left out
        every = np.array([i for i in range(len(cats)) if cats[i] in mine or not args.only_ours], dtype=int)
        fold_of = fold_of_objects(cats, every, groups, cfg.protocol.folds, cfg.protocol.seed)
        fold_of[np.setdiff1d(np.arange(len(cats)), keep)] = -1
    else:
        fold_of = fold_of_objects(cats, keep, groups, cfg.protocol.folds, cfg.protocol.seed)
    write_json(out / "setup.json", {"overrides": args.overrides, "per_category": args.per_category,
                                    "subset_seed": args.subset_seed, "only_ours": args.only_ours,
                                    "keep_folds": args.keep_folds,
                                    "fold_seed": cfg.protocol.seed,
                                    "fold_groups": groups, "kept": [dataset.names[i] for i in keep],
                                    "meta": metadata("cpu")})
    clouds = dataset.clouds(progress=True)
    seg_cfg = cfg.segmenter_cfg()
    store = cached_store(cfg, clouds, seg_cfg)
    rec_path = out / "records.jsonl"
    done = {r["name"] for r in _records(rec_path)}
    with rec_path.open("a") as f:
        for k in range(cfg.protocol.folds):
            test = [int(i) for i in np.nonzero(fold_of == k)[0] if dataset.names[i] not in done]
            if not test:
                continue
            train = np.nonzero((fold_of >= 0) & (fold_of != k))[0]
            seg = BishSegmenter(fold_bank(store, train, seg_cfg), seg_cfg)
            for obj in tqdm(test, desc=f"{args.name} fold {k}"):
                cloud = clouds[obj]
                t0 = time.process_time()
                index = render_views(CloudBatch.from_clouds([cloud]), seg_cfg.views, seg_cfg.render).index
                views = seg.test_views(index, store.test_h[obj], store.test_v[obj])
                scores = seg.categorize_views(views)[0]
                c_true = seg.bank.categories.index(cloud.category)
                labels = seg.segment_views(cloud, views, 0, c_true).labels.cpu()
                known = cloud.labels >= 0
                right = int((labels[known] == cloud.labels[known]).sum())
                rec = {"name": cloud.name, "category": cloud.category, "fold": k,
                       "predicted": seg.bank.categories[int(scores.argmin())],
                       "scores": dict(zip(seg.bank.categories, scores.tolist(), strict=True)),
                       "num_points": int(known.sum()), "num_correct_true": right,
                       "cpu_s": time.process_time() - t0}
                f.write(json.dumps(rec) + "\n")
                f.flush()


def near_check(args) -> None:
    """Smallest camera depth (m) of any surfel centre of any cloud over every view."""
    cfg = build(EvalCfg, compose("evaluate", args.overrides))
    dataset = ObjectDataset.from_cfg(cfg.data, progress=True)
    rot = view_rotations(cfg.views)
    W = cfg.render.image_size
    f = float(cfg.render.focal or W)
    depths = []
    for cloud in dataset.clouds(progress=True):
        pts = cloud.points[None].double()
        center, r_bb = cloud_frame(pts, torch.tensor([pts.shape[1]]))
        w2c = invert_rigid(camera_poses(rot.double(), camera_distance(r_bb, f, W)))[0]   # [V, 4, 4]
        z = torch.einsum("vj,nj->vn", w2c[:, 2, :3], pts[0] - center) + w2c[:, 2, 3:]
        depths.append((cloud.name, float(z.min()), float(r_bb[0])))
    name, zmin, r = min(depths, key=lambda x: x[1])
    res = {"near_m": cfg.render.near, "min_depth_m": zmin, "cloud": name, "its_r_bb_m": r,
           "clouds": len(depths), "clipped_by_near": zmin < cfg.render.near}
    print(res)
    write_json(Path(args.out) / "near_check.json", {**res, "overrides": args.overrides, "meta": metadata("cpu")})


def accuracies(recs: list[dict], categories: list[str] | None = None) -> dict:
    """Cat. and Segm. (%) of records, each cloud categorized among ``categories`` (default: its run's bank)."""
    if categories is not None:
        cs = sorted(categories)
        recs = [r for r in recs if r["category"] in categories]
        pred = [min(cs, key=lambda c, r=r: r["scores"][c]) for r in recs]     # ties: the first, as argmin
    else:
        pred = [r["predicted"] for r in recs]
    right = [p == r["category"] for p, r in zip(pred, recs, strict=True)]
    pts = sum(r["num_points"] for r, ok in zip(recs, right, strict=True) if ok)
    got = sum(r["num_correct_true"] for r, ok in zip(recs, right, strict=True) if ok)
    per_cloud = [r["num_correct_true"] / r["num_points"] for r, ok in zip(recs, right, strict=True) if ok]
    return {"clouds": len(recs), "points": sum(r["num_points"] for r in recs),
            "cat_acc": 100.0 * sum(right) / len(recs) if recs else None,
            "seg_acc": 100.0 * got / pts if pts else None,
            "seg_acc_cloud_mean": 100.0 * float(np.mean(per_cloud)) if per_cloud else None}


def per_category(recs: list[dict], categories: list[str] | None = None) -> dict:
    """Per category: its clouds' accuracies, each categorized among ``categories`` (default: its run's bank)."""
    cats = categories or sorted({r["category"] for r in recs})
    return {c: accuracies([r for r in recs if r["category"] == c], categories) for c in cats}


def without_each(recs: list[dict], categories: list[str]) -> dict:
    """The means over the other 14 categories (categorized among those 14) when each category is left out."""
    return {c: accuracies(recs, [x for x in categories if x != c]) for c in categories}


def summary(args) -> None:
    root = Path(args.root)
    runs = {p.parent.name: _records(p) for p in sorted(root.glob("*/records.jsonl"))}
    setups = {n: json.loads((root / n / "setup.json").read_text()) for n in runs}
    mine = ours()
    res: dict = {"paper": PAPER, "ours_categories": mine, "runs": {}}
    for n, recs in runs.items():
        cats = sorted({r["category"] for r in recs})
        res["runs"][n] = {"overrides": setups[n]["overrides"], "per_category": setups[n]["per_category"],
                          "subset_seed": setups[n]["subset_seed"], "keep_folds": setups[n].get("keep_folds", False),
                          **accuracies(recs),
                          "ours_15": accuracies(recs, mine) if set(mine) <= set(cats) else None,
                          "by_category": per_category(recs, mine if set(mine) <= set(cats) else None),
                          "cpu_s_median": float(np.median([r["cpu_s"] for r in recs])) if recs else None}
    base = runs.get(args.baseline)
    if base:
        res["h1_categories"] = h1(base, mine)
        res["h2_subsets_approx"] = h2_approx(base, mine, args.draws)
    for kf in (False, True):
        ex = {n: res["runs"][n]["ours_15"] for n in runs
              if setups[n]["per_category"] == 19 and setups[n].get("keep_folds", False) == kf}
        cat = [a["cat_acc"] for a in ex.values()]
        seg = [a["seg_acc"] for a in ex.values()]
        res[f"h2_subsets_exact{'_full_folds' if kf else '_new_folds'}"] = {
            "runs": ex, "cat_range": [min(cat), max(cat)] if cat else None,
            "seg_range": [min(seg), max(seg)] if seg else None}
    nc = Path(args.root) / "near_check.json"
    if nc.is_file():
        res["near_check"] = json.loads(nc.read_text())
    res["meta"] = metadata("cpu")
    write_json(Path(args.json), res)
    if args.md:
        Path(args.md).write_text(markdown(res, args.baseline))
    print(json.dumps({n: {k: v for k, v in r.items() if k in ("clouds", "cat_acc", "seg_acc", "ours_15")}
                      for n, r in res["runs"].items()}, indent=1))


def h1(recs: list[dict], mine: list[str]) -> dict:
    """Which categories: ours, each one left out, each one swapped for an outside category, every 15 of 19."""
    cats = sorted({r["category"] for r in recs})
    others = [c for c in cats if c not in mine]
    swaps = {f"-{w} +{e}": accuracies(recs, [c for c in mine if c != w] + [e]) for w in mine for e in others}
    every = []
    for sub in itertools.combinations(cats, len(mine)):
        a = accuracies(recs, list(sub))
        every.append((a["cat_acc"], a["seg_acc"], sub))
    cat = np.array([e[0] for e in every])
    seg = np.array([e[1] for e in every])
    best = max(every, key=lambda e: e[0] + e[1])
    o = accuracies(recs, mine)
    return {"ours": o, "ours_without": without_each(recs, mine), "swaps": swaps,
            "outside_categories": per_category([r for r in recs if r["category"] in others]),
            "every_15_of_19": {
                "below_ours_cat": int((cat < o["cat_acc"]).sum()), "below_ours_seg": int((seg < o["seg_acc"]).sum()),
                "subsets": len(every), "cat_min": float(cat.min()), "cat_median": float(np.median(cat)),
                "cat_max": float(cat.max()), "seg_min": float(seg.min()), "seg_median": float(np.median(seg)),
                "seg_max": float(seg.max()),
                "reach_paper_cat": int((cat >= PAPER["cat_acc"]).sum()),
                "reach_paper_seg": int((seg >= PAPER["seg_acc"]).sum()),
                "reach_paper_both": int(((cat >= PAPER["cat_acc"]) & (seg >= PAPER["seg_acc"])).sum()),
                "best_sum": {"categories": list(best[2]), "cat_acc": best[0], "seg_acc": best[1]}}}


def h2_approx(recs: list[dict], mine: list[str], draws: int) -> dict:
    """The baseline's records re-aggregated over random 19-of-20 test subsets per category (banks unchanged)."""
    recs = [r for r in recs if r["category"] in mine]
    by_cat = {c: [i for i, r in enumerate(recs) if r["category"] == c] for c in mine}
    rng = np.random.default_rng(0)
    cat, seg = [], []
    for _ in range(draws):
        drop = {int(rng.choice(ix)) for ix in by_cat.values()}
        a = accuracies([r for i, r in enumerate(recs) if i not in drop], mine)
        cat.append(a["cat_acc"])
        seg.append(a["seg_acc"])

    def stats(x):
        x = np.array(x)
        return {"mean": float(x.mean()), "std": float(x.std()), "min": float(x.min()), "max": float(x.max()),
                "p05": float(np.percentile(x, 5)), "p95": float(np.percentile(x, 95))}
    return {"draws": draws, "cat_acc": stats(cat), "seg_acc": stats(seg)}


def _f(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def markdown(res: dict, baseline: str) -> str:
    """The result tables (aggregates only)."""
    base = res["runs"][baseline]["ours_15"] if baseline in res["runs"] else None
    out = ["| run | settings | clouds | Cat. (%) | Segm. (%) | Δ Cat. | Δ Segm. |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    for n, r in res["runs"].items():
        a = r["ours_15"] or r
        sets = " ".join(r["overrides"]) + (f" 19/category seed {r['subset_seed']}" if r["per_category"] else "")
        sets += " (full run's folds)" if r.get("keep_folds") else ""
        d = [a["cat_acc"] - base["cat_acc"], a["seg_acc"] - base["seg_acc"]] if base else [None, None]
        out.append(f"| {n} (our 15) | {sets} | {a['clouds']} | {_f(a['cat_acc'])} | {_f(a['seg_acc'])} | "
                   f"{_f(d[0])} | {_f(d[1])} |")
    out.append(f"| paper | | 285 | {PAPER['cat_acc']:.2f} | {PAPER['seg_acc']:.2f} | "
               + (f"{PAPER['cat_acc'] - base['cat_acc']:.2f} | {PAPER['seg_acc'] - base['seg_acc']:.2f} |"
                  if base else "| |"))
    h = res.get("h1_categories")
    if h:
        by = res["runs"][baseline]["by_category"]
        out += ["", "| category | Cat. (%) | Segm. (%) | Cat. without it | Segm. without it |",
                "| --- | --- | --- | --- | --- |"]
        for c, a in by.items():
            w = h["ours_without"][c]
            out.append(f"| {c} | {_f(a['cat_acc'])} | {_f(a['seg_acc'])} | {_f(w['cat_acc'])} | "
                       f"{_f(w['seg_acc'])} |")
        for c, a in h["outside_categories"].items():
            out.append(f"| ({c}, outside; among all 19) | {_f(a['cat_acc'])} | {_f(a['seg_acc'])} | | |")
        out += ["", "| our 15, one swapped | Cat. (%) | Segm. (%) |", "| --- | --- | --- |"]
        for k, a in sorted(h["swaps"].items(), key=lambda x: -x[1]["cat_acc"] - x[1]["seg_acc"])[:10]:
            out.append(f"| {k} | {_f(a['cat_acc'])} | {_f(a['seg_acc'])} |")
        e = h["every_15_of_19"]
        out += ["", f"Every 15 of the 19 categories ({e['subsets']} choices): Cat. {_f(e['cat_min'])} / "
                f"{_f(e['cat_median'])} / {_f(e['cat_max'])} (min / median / max), Segm. {_f(e['seg_min'])} / "
                f"{_f(e['seg_median'])} / {_f(e['seg_max'])}; below ours: {e['below_ours_cat']} (Cat.), "
                f"{e['below_ours_seg']} (Segm.); reaching the paper: {e['reach_paper_cat']} (Cat.), "
                f"{e['reach_paper_seg']} (Segm.), {e['reach_paper_both']} (both)."]
    a = res.get("h2_subsets_approx")
    if a:
        out += ["", f"19 of 20 test clouds per category, banks unchanged ({a['draws']} draws): Cat. "
                f"{_f(a['cat_acc']['mean'])} ± {_f(a['cat_acc']['std'])} (5-95 %: {_f(a['cat_acc']['p05'])}"
                f"-{_f(a['cat_acc']['p95'])}), Segm. {_f(a['seg_acc']['mean'])} ± {_f(a['seg_acc']['std'])} "
                f"(5-95 %: {_f(a['seg_acc']['p05'])}-{_f(a['seg_acc']['p95'])})."]
    if h:
        by = res["runs"][baseline]["by_category"]
        cm = float(np.mean([a["seg_acc"] for a in by.values() if a["seg_acc"] is not None]))
        out += ["", f"Segm. by other averages (baseline, our 15): points pooled (the paper's words) "
                f"{_f(h['ours']['seg_acc'])}, mean over clouds {_f(h['ours']['seg_acc_cloud_mean'])}, "
                f"mean over categories {_f(cm)}."]
    nc = res.get("near_check")
    if nc:
        out += ["", f"Near plane: the smallest camera depth of any surfel centre over {nc['clouds']} clouds and all "
                f"views is {nc['min_depth_m']:.4f} m (near = {nc['near_m']} m: clipped = {nc['clipped_by_near']})."]
    return "\n".join(out) + "\n"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("name")
    r.add_argument("overrides", nargs="*")
    r.add_argument("--out", default="outputs/fidelity_gap")
    r.add_argument("--per-category", type=int, default=None)
    r.add_argument("--subset-seed", type=int, default=0)
    r.add_argument("--only-ours", action="store_true", help="keep only our 15 categories (e.g. of data=psb)")
    r.add_argument("--keep-folds", action="store_true",
                   help="with --per-category: the folds of all objects, the dropped ones left out (no new split)")
    n = sub.add_parser("near-check")
    n.add_argument("overrides", nargs="*")
    n.add_argument("--out", default="outputs/fidelity_gap")
    s = sub.add_parser("summary")
    s.add_argument("root")
    s.add_argument("--json", required=True)
    s.add_argument("--md", default=None, help="also write the tables as Markdown")
    s.add_argument("--baseline", default="psb19")
    s.add_argument("--draws", type=int, default=2000)
    a = p.parse_args(argv)
    {"run": run, "near-check": near_check, "summary": summary}[a.cmd](a)


if __name__ == "__main__":
    main()
