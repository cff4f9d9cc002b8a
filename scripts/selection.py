"""Issue 17's selection protocol: measurements on fold seeds disjoint from the reported ones (0-9), cheap and resumable.

``yaw``: accuracy against the test clouds' yaw (pose robustness). One view store (every object rendered and cut
once, :func:`~bishtorch.eval.protocol.build_view_store`) serves every variant and angle; each test cloud of the
chosen folds is turned by each angle (``protocol.yaw_deg``'s path, :func:`~bishtorch.eval.protocol.evaluate_cloud`)
and run through each segmenter variant (:data:`VARIANTS`), the bank unchanged. Clouds are visited one at a time,
all angles and variants of a cloud together, so a partial run is still a paired comparison on fewer clouds. One
JSON line per (variant, angle, cloud) in ``<out>/records.jsonl``; a rerun skips the lines already there.

``summary``: the per-variant, per-angle accuracies (the paper's definitions, :mod:`bishtorch.eval.summary`) over
the clouds every variant and angle has, written as JSON (and a figure with ``--png``)::

    python scripts/selection.py yaw data=procedural data.per_category=10 protocol.seed=100 \\
        --variants paper search3 --out outputs/selection/yaw-procedural
    python scripts/selection.py summary outputs/selection/yaw-procedural \\
        --json experiments/selection/yaw_procedural.json --png experiments/selection/yaw_procedural.png

Overrides (``key=value``) are those of ``bishtorch evaluate`` (``configs/evaluate.yaml``); ``protocol.seed`` is the
fold seed (keep it outside 0-9, the reported folds).
"""

import argparse
import dataclasses
import hashlib
import json
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from tqdm.auto import tqdm

from bishtorch.cli.hydra_compose import compose
from bishtorch.cli.settings import EvalCfg
from bishtorch.config.convert import build
from bishtorch.data.dataset import ObjectDataset, stratified_folds
from bishtorch.eval.protocol import build_view_store, evaluate_cloud, fold_bank
from bishtorch.ops.slab_dp import INF_COST
from bishtorch.paths import cache_dir
from bishtorch.pipeline.match import category_scores
from bishtorch.pipeline.render import render_views
from bishtorch.pipeline.segmenter import BishSegmenter
from bishtorch.provenance import metadata, write_bytes, write_json
from bishtorch.structures import CloudBatch

YAWS = tuple(float(a) for a in range(0, 50, 5))

# yaw variants: name -> (bish overrides, bank overrides) applied to the run's settings
VARIANTS = {
    "paper": ({}, {}),
    "search3": ({"yaw_search_deg": (0.0, 15.0, 30.0)}, {}),
    "search5": ({"yaw_search_deg": (0.0, 9.0, 18.0, 27.0, 36.0)}, {}),
    "eq4": ({"categorize": "eq4"}, {}),
    "eq4-search5p": ({"categorize": "eq4", "yaw_search_deg": (0.0, 9.0, 18.0, 27.0, 36.0),
                      "yaw_search_score": "prototypes"}, {}),
}
K_PROTOS = (2, 3, 5, 8)                                        # ablation: prototypes per category
SEG_VARIANTS = {"top1-knn": {}, "top3-knn": {"top_k": 3}}     # the graph cut: 30-50 s on a 25k-point cloud


def variant_cfg(seg_cfg, name: str):
    bish, bank = VARIANTS[name]
    return dataclasses.replace(seg_cfg, bish=dataclasses.replace(seg_cfg.bish, **bish),
                               bank=dataclasses.replace(seg_cfg.bank, **bank))


def cached_store(cfg, clouds, seg_cfg):
    """The view store of ``clouds`` under ``seg_cfg``, cached in ``$BISHTORCH_CACHE/stores`` (keyed by the data,
    views, render, bank and slab settings), so that a resumed run does not render and cut everything again."""
    d = dataclasses.asdict(cfg.data)
    d.pop("cache_dir", None)
    key = {"data": d, "views": dataclasses.asdict(seg_cfg.views), "render": dataclasses.asdict(seg_cfg.render),
           "bank": dataclasses.asdict(seg_cfg.bank), "k_test": seg_cfg.bish.k_test, "mode": seg_cfg.bish.mode,
           "names": [c.name for c in clouds]}
    digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:16]
    path = Path(cfg.data.cache_dir or cache_dir()) / "stores" / f"store-{cfg.data.name}-{digest}.pt"
    if path.is_file():
        return torch.load(path, weights_only=False)
    t0 = time.perf_counter()
    store = build_view_store(clouds, seg_cfg, cfg.protocol.batch_clouds, progress=True)
    print(f"view store: {time.perf_counter() - t0:.0f} s", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(store, tmp)
    tmp.replace(path)
    return store


class Setup(NamedTuple):
    cfg: EvalCfg
    out: Path
    dataset: ObjectDataset
    clouds: list
    seg_cfg: object
    store: object
    folds: list


def setup(args, **extra) -> Setup:
    """Settings (refusing the reported fold seeds 0-9), the output folder with ``setup.json``, the data, the cached
    view store and the folds."""
    cfg = build(EvalCfg, compose("evaluate", args.overrides))
    if cfg.protocol.seed < 10:
        raise SystemExit(f"protocol.seed={cfg.protocol.seed}: fold seeds 0-9 are the reported folds, select on others")
    torch.set_num_threads(cfg.threads or 1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "setup.json", {"overrides": args.overrides, "folds": args.folds, "fold_seed": cfg.protocol.seed,
                                    **extra, "meta": metadata("cpu")})
    dataset = ObjectDataset.from_cfg(cfg.data, progress=True)
    clouds = dataset.clouds(progress=True)
    seg_cfg = cfg.segmenter_cfg()
    folds = stratified_folds(dataset.object_categories, cfg.protocol.folds, cfg.protocol.seed)
    return Setup(cfg, out, dataset, clouds, seg_cfg, cached_store(cfg, clouds, seg_cfg), folds)


def _records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line] if path.is_file() else []


def round_robin(folds: list, fold_ids: list[int], categories: list[str], per_category: int | None = None
                ) -> list[tuple[int, int]]:
    """``(fold, object)`` test pairs in rounds: round ``r`` holds the ``r``-th test object of every category in every
    fold, so that a run stopped early has measured every category alike; ``per_category`` rounds at most."""
    lists = {(k, c): [o for o in folds[k].test.tolist() if categories[o] == c] for k in fold_ids
             for c in dict.fromkeys(categories)}
    rounds = max(map(len, lists.values())) if per_category is None else per_category
    return [(k, objs[r]) for r in range(rounds) for (k, _), objs in lists.items() if r < len(objs)]


def run_yaw(args) -> None:
    st = setup(args, variants={v: VARIANTS[v] for v in args.variants}, yaws=args.yaws, per_category=args.per_category)
    rec_path = st.out / "records.jsonl"
    done = {(r["variant"], r["yaw_deg"], r["name"]) for r in _records(rec_path)}
    segs: dict = {}
    for k in args.folds:                                      # variants with the same bank share it and its slabs
        banks: dict = {}
        segs[k] = {}
        for v in args.variants:
            cfg = variant_cfg(st.seg_cfg, v)
            key = json.dumps(dataclasses.asdict(cfg.bank), sort_keys=True)
            if key not in banks:
                banks[key] = BishSegmenter(fold_bank(st.store, st.folds[k].train, cfg), cfg)
            segs[k][v] = BishSegmenter(banks[key].bank, cfg)
            segs[k][v]._prepared = banks[key]._prepared
    with rec_path.open("a") as f:
        for k, obj in tqdm(round_robin(st.folds, args.folds, st.dataset.object_categories, args.per_category)):
            for yaw in args.yaws:
                for v, seg in segs[k].items():
                    if (v, yaw, st.dataset.names[obj]) in done:
                        continue
                    rec = evaluate_cloud(seg, st.store, st.clouds[obj], obj, yaw_deg=yaw).record
                    rec = {"variant": v, "fold": k, "yaw_deg": yaw, "turn_deg": rec.get("turn_deg", 0.0), **rec}
                    f.write(json.dumps(rec) + "\n")
                    f.flush()


def run_cost(args) -> None:
    """CPU seconds per cloud (one thread) of :func:`~bishtorch.eval.protocol.evaluate_cloud` under each variant,
    on the first ``--clouds`` test clouds (round-robin over categories) of fold 0, at yaw 0, each variant timed on
    the same clouds one after the other."""
    st = setup(args, variants={v: VARIANTS[v] for v in args.variants})
    fold = st.folds[0]
    objs = [o for _, o in round_robin(st.folds, [0], st.dataset.object_categories)][:args.clouds]
    out = {}
    for v in args.variants:
        cfg = variant_cfg(st.seg_cfg, v)
        seg = BishSegmenter(fold_bank(st.store, fold.train, cfg), cfg)
        evaluate_cloud(seg, st.store, st.clouds[objs[0]], objs[0])                 # warm-up: bank slabs prepared
        cpu = []
        for o in objs:
            t0 = time.process_time()
            evaluate_cloud(seg, st.store, st.clouds[o], o)
            cpu.append(time.process_time() - t0)
        out[v] = {"cpu_s_median": float(np.median(cpu)), "cpu_s_mean": float(np.mean(cpu)), "clouds": len(cpu)}
        print(v, out[v], flush=True)
    write_json(st.out / "cost.json", {"overrides": args.overrides, "variants": out, "meta": metadata("cpu")})


def categorize_all(D, valid, bank, protos: dict[int, list[list[int]]]) -> dict[str, int]:
    """Predicted category index of one cloud under each scoring variant, from its distances to every image.

    Args:
        D: ``[V, M]`` distances of the cloud's views to every image of the fold's bank (``INF_COST`` = no match).
        valid: ``[V]`` views that show the cloud.
        bank: the fold's bank (``image_object [M]``, ``object_category [O]``).
        protos: per K, the prototype objects of each category (k-medoids, as the runs).
    """
    C = len(bank.categories)
    d = D.double().masked_fill(D >= INF_COST, float("inf"))
    rel = d.masked_fill(~valid[:, None], 0.0)                   # unused views add nothing (released score)
    obj, ocat = bank.image_object, bank.object_category
    icat = ocat[obj]
    out = {}
    for k, ps in protos.items():
        idx = torch.nonzero(torch.isin(obj, torch.tensor([o for p in ps for o in p]))).flatten()
        out[f"K={k}"] = int(category_scores(rel[None][:, :, idx], icat[idx], C)[0].argmin())
    eq4 = category_scores(rel[None], icat, C)[0]
    out["eq4"] = int(eq4.argmin())
    per_obj = torch.full((len(valid), len(ocat)), float("inf"), dtype=torch.float64)
    per_obj = per_obj.scatter_reduce(1, obj[None].expand(len(valid), -1), rel, "amin")   # [V, O] per-object minima
    obj_sum = per_obj.sum(0)                                                            # [O] released sum per object
    out["nearest-object"] = int(ocat[int(obj_sum.argmin())])
    out["best3-objects"] = int(torch.stack([obj_sum[ocat == c].sort().values[:3].mean() for c in range(C)]).argmin())
    dv = d[valid]                                                                       # [n, M]
    top = dv.sort(dim=1, stable=True).indices[:, :5]                                    # [n, 5]
    votes = torch.zeros(C, dtype=torch.float64)
    votes.index_add_(0, icat[top].flatten(), ((1 + dv.gather(1, top[:, :1])) / (1 + dv.gather(1, top))).flatten())
    order = eq4.sort(stable=True).indices                                               # ties: the better eq4 score
    out["view-votes-top5"] = int(order[int(votes[order].argmax())])
    return out


def run_ablation(args) -> None:
    """Per test cloud of the chosen folds: its distances to every training image once (categorization variants,
    :func:`categorize_all`), and its segmentation with the true category under each :data:`SEG_VARIANTS` (the
    segmentation of a correctly categorized cloud does not depend on how it was categorized)."""
    seg_variants = {v: SEG_VARIANTS[v] for v in args.seg_variants}
    st = setup(args, k_protos=K_PROTOS, seg_variants=seg_variants)
    rec_path = st.out / "records.jsonl"
    done = {r["name"] for r in _records(rec_path)}
    clock = time.process_time                                  # CPU seconds of this process (one thread)
    pairs = round_robin(st.folds, args.folds, st.dataset.object_categories)
    with rec_path.open("a") as f:
        for k in args.folds:                                   # one fold's bank in memory at a time
            todo = [o for kk, o in pairs if kk == k and st.dataset.names[o] not in done]
            if not todo:
                continue
            bank = fold_bank(st.store, st.folds[k].train, st.seg_cfg)
            protos = {kp: bank.prototypes if kp == st.seg_cfg.bank.k_proto else fold_bank(
                st.store, st.folds[k].train, dataclasses.replace(st.seg_cfg, bank=dataclasses.replace(
                    st.seg_cfg.bank, k_proto=kp))).prototypes for kp in K_PROTOS}
            seg = BishSegmenter(bank, st.seg_cfg)
            segs = {v: BishSegmenter(bank, dataclasses.replace(st.seg_cfg, bish=dataclasses.replace(
                st.seg_cfg.bish, **o))) for v, o in seg_variants.items()}
            for sv in segs.values():
                sv._prepared = seg._prepared                   # one set of prepared bank slabs per fold
            every = torch.arange(len(seg.bank.image_object))
            for obj in tqdm(todo, desc=f"fold {k}"):
                name, cloud = st.dataset.names[obj], st.clouds[obj]
                t = {"cut": st.store.cut_s[obj]}
                t0 = clock()
                index = render_views(CloudBatch.from_clouds([cloud]), st.seg_cfg.views, st.seg_cfg.render).index
                t1 = clock()
                test = seg.test_views(index, st.store.test_h[obj], st.store.test_v[obj])
                c_paper = int(seg.categorize_views(test)[0].argmin())
                t2 = clock()
                D = seg._distances(test, every, "all")[0]                               # [V, M]
                t3 = clock()
                t.update({"render": t1 - t0, "categorize_K=2": t2 - t1, "categorize_eq4": t3 - t2})
                pred = categorize_all(D, test.valid[0], seg.bank, protos)
                if pred["K=2"] != c_paper:
                    raise RuntimeError(f"{name}: K=2 from the full matrix ({pred['K=2']}) differs from the "
                                       f"segmenter's ({c_paper})")
                c_true = seg.bank.categories.index(cloud.category)
                known = cloud.labels >= 0
                correct = {}
                for v, sv in segs.items():
                    t4 = clock()
                    lab = sv.segment_views(cloud, test, 0, c_true).labels.cpu()
                    t[f"segment_{v}"] = clock() - t4
                    correct[v] = int((lab[known] == cloud.labels[known]).sum())
                rec = {"name": name, "category": cloud.category, "fold": k, "num_points": int(known.sum()),
                       "images": {"K=2": int(len(seg.bank.prototype_images())), "eq4": len(every)},
                       "predicted": {v: seg.bank.categories[c] for v, c in pred.items()},
                       "num_correct_true_category": correct, "time_s": t}
                f.write(json.dumps(rec) + "\n")
                f.flush()


def summarize(records: list[dict]) -> dict:
    """Per variant and angle: cat %, segm % (points of the correctly categorized clouds, pooled), median s per
    cloud, over the clouds that every (variant, angle) has."""
    keys = {(r["variant"], r["yaw_deg"]) for r in records}
    names = set.intersection(*({r["name"] for r in records if (r["variant"], r["yaw_deg"]) == k} for k in keys))
    out: dict = {}
    for v in sorted({k[0] for k in keys}):
        rows = []
        for yaw in sorted({k[1] for k in keys if k[0] == v}):
            rs = [r for r in records if r["variant"] == v and r["yaw_deg"] == yaw and r["name"] in names]
            right = [r for r in rs if r["predicted"] == r["category"]]
            pts = sum(r["num_points"] for r in right)
            rows.append({"yaw_deg": yaw, "cat_acc": 100.0 * len(right) / len(rs),
                         "seg_acc": 100.0 * sum(r["num_correct"] for r in right) / pts if pts else None,
                         "time_s_median": float(np.median([r["time_s"]["total"] for r in rs])),
                         "turns_kept": {str(t): sum(r["turn_deg"] == t for r in rs) for t in
                                        sorted({r["turn_deg"] for r in rs})}})
        cat = [r["cat_acc"] for r in rows]
        seg = [r["seg_acc"] for r in rows if r["seg_acc"] is not None]
        out[v] = {"by_yaw": rows, "cat_mean": float(np.mean(cat)), "cat_min": min(cat), "cat_max": max(cat),
                  "seg_mean": float(np.mean(seg)), "seg_min": min(seg), "seg_max": max(seg)}
    return {"clouds": len(names), "variants": out}


def _pooled(records: list[dict], right: list[bool], seg: str) -> float | None:
    pts = sum(r["num_points"] for r, ok in zip(records, right, strict=True) if ok)
    got = sum(r["num_correct_true_category"][seg] for r, ok in zip(records, right, strict=True) if ok)
    return 100.0 * got / pts if pts else None


def ablation_rows(records: list[dict], mode: str) -> list[dict]:
    """Rows of the ablation table from :func:`run_ablation`'s records (one mode): each categorization variant with
    the paper's segmentation (top-1, kNN), the best categorizations with each segmentation variant, and each
    segmentation with the true category (its ceiling). Time per cloud = render + cut + categorization + segmentation,
    medians over the clouds of the stages as measured; a ``K=k`` categorization other than 2 is the eq. 4 time
    scaled by its share of the images (``15 k 40`` of them), so marked derived."""
    def t_cat(r, v):
        if v == "K=2":
            return r["time_s"]["categorize_K=2"]
        if v.startswith("K="):
            share = int(v[2:]) / 2 * r["images"]["K=2"] / r["images"]["eq4"]
            return min(1.0, share) * r["time_s"]["categorize_eq4"]
        return r["time_s"]["categorize_eq4"]

    def row(cat: str | None, seg: str) -> dict:
        right = [True] * len(records) if cat is None else [r["predicted"][cat] == r["category"] for r in records]
        t = [r["time_s"]["render"] + r["time_s"]["cut"] + (0.0 if cat is None else t_cat(r, cat))
             + r["time_s"][f"segment_{seg}"] for r in records]
        per_cat = {}
        for c in sorted({r["category"] for r in records}):
            rs = [ok for r, ok in zip(records, right, strict=True) if r["category"] == c]
            per_cat[c] = 100.0 * sum(rs) / len(rs)
        return {"mode": mode, "categorize": cat or "true category (ceiling)", "segment": seg,
                "cat_acc": 100.0 * sum(right) / len(records), "seg_acc": _pooled(records, right, seg),
                "time_s_median": float(np.median(t)),
                "time_derived": cat is not None and cat.startswith("K=") and cat != "K=2", "per_category": per_cat}

    cats = list(records[0]["predicted"])
    segs = list(records[0]["num_correct_true_category"])
    rows = [row(c, segs[0]) for c in cats]
    best = sorted(cats, key=lambda c: -rows[cats.index(c)]["cat_acc"])[:2]
    rows += [row(c, s) for c in best for s in segs[1:]]
    rows += [row(None, s) for s in segs]
    return rows


def ablation_markdown(result: dict) -> str:
    lines = ["# Selection protocol: ablation on PSB 15, Pi1, fold seed "
             f"{result['fold_seed']} ({result['clouds']} test clouds; never the reported seeds 0-9)", "",
             "Generated by `scripts/selection.py ablation-summary`. Cat. = test clouds put in the right category; "
             "Segm. = points of the correctly categorized clouds with the right label (pooled, the paper's "
             "definition). Every categorization variant scores the same distance matrix (each test view against "
             "every training image of its fold); the segmentation of a cloud with the true category is run once "
             "per segmentation variant, and a categorization variant's Segm. pools the clouds it categorized "
             "right. Time per cloud: median of render + cut + categorization + segmentation as measured on "
             "this shared 2-core CPU (one thread, nice 19, other work running: upper bounds; * = scaled from "
             "the eq. 4 time by the share of images).", "",
             "| mode | categorization | segmentation | Cat. (%) | Segm. (%) | s / cloud |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in result["rows"]:
        seg = "–" if r["seg_acc"] is None else f"{r['seg_acc']:.2f}"
        lines.append(f"| {r['mode']} | {r['categorize']} | {r['segment']} | {r['cat_acc']:.2f} | {seg} | "
                     f"{r['time_s_median']:.2f}{'*' if r['time_derived'] else ''} |")
    cats = list(result["rows"][0]["per_category"])
    lines += ["", "Categorization per category (%), with the paper's segmentation:", "",
              "| mode | categorization | " + " | ".join(cats) + " |", "| --- | --- | " + " | ".join("---" for _ in cats)
              + " |"]
    for r in result["rows"]:
        if r["segment"] == "top1-knn" and not r["categorize"].startswith("true"):
            lines.append(f"| {r['mode']} | {r['categorize']} | "
                         + " | ".join(f"{r['per_category'][c]:.0f}" for c in cats) + " |")
    return "\n".join(lines) + "\n"


def select(ablation: dict, yaw: dict, plain: str, search: str) -> dict:
    """The selection rule of ``experiments/selection/README.md`` applied to the ablation table and a yaw summary
    (``plain`` / ``search``: the chosen mode's yaw variants without and with the search)."""
    rows = ablation["rows"]
    pick: dict = {"steps": []}
    cands = {}
    for mode in dict.fromkeys(r["mode"] for r in rows):
        cat_rows = [r for r in rows if r["mode"] == mode and r["segment"] == "top1-knn"
                    and not r["categorize"].startswith("true")]
        best = max(r["cat_acc"] for r in cat_rows)
        near = [r for r in cat_rows if r["cat_acc"] >= best - 1.0]
        cands[mode] = min(near, key=lambda r: r["time_s_median"])
        pick["steps"].append(f"1. {mode}: best Cat. {best:.2f} %; within 1 point: "
                             f"{', '.join(r['categorize'] for r in near)}; cheapest: {cands[mode]['categorize']}")
    mode = max(cands, key=lambda m: cands[m]["seg_acc"])
    pick["steps"].append("3. mode: " + ", ".join(f"{m} {r['categorize']} Segm. {r['seg_acc']:.2f} %"
                                                 for m, r in cands.items()) + f" -> {mode}")
    ceil = [r for r in rows if r["mode"] == mode and r["categorize"].startswith("true")]
    best = max(r["seg_acc"] for r in ceil)
    seg = min([r for r in ceil if r["seg_acc"] >= best - 0.2], key=lambda r: r["time_s_median"])
    pick["steps"].append(f"2. segmentation ({mode}, true category): " + ", ".join(
        f"{r['segment']} {r['seg_acc']:.2f} %" for r in ceil) + f" -> {seg['segment']}")
    spread = {v: {"cat": yaw["variants"][v]["cat_max"] - yaw["variants"][v]["cat_min"],
                  "seg": yaw["variants"][v]["seg_max"] - yaw["variants"][v]["seg_min"]} for v in (plain, search)}
    unflat = max(spread[plain].values()) > 2.0
    flatter = sum(spread[search].values()) < sum(spread[plain].values())
    pick["steps"].append(f"4. yaw ({yaw['clouds']} clouds): spread of Cat. / Segm. over 0-45 degrees without the "
                         f"search {spread[plain]['cat']:.1f} / {spread[plain]['seg']:.1f} points, with it "
                         f"{spread[search]['cat']:.1f} / {spread[search]['seg']:.1f} -> search "
                         f"{'on' if unflat and flatter else 'off'}")
    pick.update({"mode": mode, "categorize": cands[mode]["categorize"], "segment": seg["segment"],
                 "yaw_search": unflat and flatter, "yaw_spread": spread})
    return pick


def plot(summary: dict, title: str) -> bytes:
    from bishtorch.viz import figure_png, pyplot

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharex=True)
    for v, s in summary["variants"].items():
        yaw = [r["yaw_deg"] for r in s["by_yaw"]]
        axes[0].plot(yaw, [r["cat_acc"] for r in s["by_yaw"]], "o-", label=v)
        axes[1].plot(yaw, [r["seg_acc"] for r in s["by_yaw"]], "o-", label=v)
    for ax, what in zip(axes, ("categorization", "segmentation"), strict=True):
        ax.set_xlabel("test cloud yaw (degrees; bank views every 45)")
        ax.set_ylabel(f"{what} (%)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{title} ({summary['clouds']} test clouds)", fontsize=10)
    fig.tight_layout()
    return figure_png(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    y = sub.add_parser("yaw", help="accuracy against yaw")
    y.add_argument("overrides", nargs="*")
    y.add_argument("--variants", nargs="+", default=["paper", "search3"], choices=sorted(VARIANTS))
    y.add_argument("--yaws", nargs="+", type=float, default=list(YAWS))
    y.add_argument("--folds", nargs="+", type=int, default=[0, 1, 2, 3])
    y.add_argument("--per-category", type=int, help="only the first N test clouds of each category per fold")
    y.add_argument("--out", required=True)
    a = sub.add_parser("ablation", help="categorization and segmentation variants on the same clouds")
    a.add_argument("overrides", nargs="*")
    a.add_argument("--folds", nargs="+", type=int, default=[0, 1, 2, 3])
    a.add_argument("--seg-variants", nargs="+", default=list(SEG_VARIANTS), choices=list(SEG_VARIANTS))
    a.add_argument("--out", required=True)
    t = sub.add_parser("cost", help="CPU seconds per cloud of each variant")
    t.add_argument("overrides", nargs="*")
    t.add_argument("--variants", nargs="+", default=["paper", "eq4", "eq4-search5p"], choices=sorted(VARIANTS))
    t.add_argument("--clouds", type=int, default=10)
    t.add_argument("--out", required=True)
    t.set_defaults(folds=[0])
    b = sub.add_parser("ablation-summary", help="the ablation table of one or more ablation run folders")
    b.add_argument("runs", nargs="+", help="MODE=FOLDER, e.g. fidelity=outputs/selection/ablation-psb15-fidelity")
    b.add_argument("--json", required=True)
    b.add_argument("--md", required=True)
    c = sub.add_parser("select", help="apply the selection rule to the ablation and yaw summaries")
    c.add_argument("ablation")
    c.add_argument("yaw")
    c.add_argument("--plain", default="eq4")
    c.add_argument("--search", default="eq4-search5p")
    c.add_argument("--json", required=True)
    s = sub.add_parser("summary", help="summarize a yaw run folder")
    s.add_argument("run")
    s.add_argument("--json", required=True)
    s.add_argument("--png")
    s.add_argument("--title", default="accuracy against yaw")
    args = ap.parse_args()
    if args.cmd == "yaw":
        run_yaw(args)
        return
    if args.cmd == "ablation":
        run_ablation(args)
        return
    if args.cmd == "cost":
        run_cost(args)
        return
    if args.cmd == "ablation-summary":
        runs = dict(a.split("=", 1) for a in args.runs)
        recs = {m: _records(Path(d) / "records.jsonl") for m, d in runs.items()}
        names = set.intersection(*({r["name"] for r in rs} for rs in recs.values()))
        rows = [row for m, rs in recs.items() for row in ablation_rows([r for r in rs if r["name"] in names], m)]
        setup0 = json.loads((Path(next(iter(runs.values()))) / "setup.json").read_text())
        result = {"runs": runs, "fold_seed": setup0["fold_seed"], "clouds": len(names), "rows": rows,
                  "setups": {m: json.loads((Path(d) / "setup.json").read_text()) for m, d in runs.items()}}
        write_json(args.json, result)
        Path(args.md).write_text(ablation_markdown(result))
        print(Path(args.md).read_text())
        return
    if args.cmd == "select":
        pick = select(json.loads(Path(args.ablation).read_text()), json.loads(Path(args.yaw).read_text()),
                      args.plain, args.search)
        write_json(args.json, {"ablation": args.ablation, "yaw": args.yaw, **pick})
        print("\n".join(pick["steps"]))
        return
    run = Path(args.run)
    records = [json.loads(line) for line in (run / "records.jsonl").read_text().splitlines() if line]
    summary = {"run": str(run), "setup": json.loads((run / "setup.json").read_text()), **summarize(records)}
    write_json(args.json, summary)
    if args.png:
        write_bytes(args.png, plot(summary, args.title))
    for v, s in summary["variants"].items():
        print(f"{v:14s} cat {s['cat_mean']:.2f} [{s['cat_min']:.2f}, {s['cat_max']:.2f}]  "
              f"segm {s['seg_mean']:.2f} [{s['seg_min']:.2f}, {s['seg_max']:.2f}]")


if __name__ == "__main__":
    main()
