"""The report's sections beyond the paper: the selection protocol, the fidelity-gap hypotheses, accuracy against
yaw and the named mode's worst and best clouds."""

from pathlib import Path

from bishtorch.eval.report.collect import Row, _rel, fmt_acc, fmt_diff, fmt_time, group_label, load_example
from bishtorch.eval.report.document import Doc
from bishtorch.eval.report.figures import fig_examples, fig_yaw
from bishtorch.eval.summary import RunFormatError
from bishtorch.provenance import read_json


def _selection(doc: Doc, folder: str | Path, figure) -> None:
    """Beyond the paper (issue 17's selection protocol): the ablation on a fold seed outside the reported ones
    (``ablation.json``), the recorded selection (``selection.json``) and the yaw curves (``yaw_*.png``)."""
    folder = Path(folder)
    ab = read_json(folder / "ablation.json")
    doc.h(2, "Beyond the paper: the selection protocol")
    doc.p(f"PSB 15, Pi1, fold seed {ab['fold_seed']} ({ab['clouds']} test clouds; never the reported seeds 0-9), "
          f"from `{_rel(folder)}`. Segm. pools the clouds each variant categorized right; the true-category rows "
          "are the segmentation ceiling. Time: median CPU seconds per cloud on the shared 2-core CPU (upper "
          "bounds; * scaled from the eq. 4 time).")
    doc.table(["mode", "categorization", "segmentation", "Cat. (%)", "Segm. (%)", "s / cloud"],
              [[r["mode"], r["categorize"], r["segment"], fmt_acc(r["cat_acc"]), fmt_acc(r["seg_acc"]),
                fmt_time(r["time_s_median"]) + ("*" if r.get("time_derived") else "")] for r in ab["rows"]])
    sel = folder / "selection.json"
    if sel.is_file():
        doc.p("Selection, by the rule written before the results (`README.md` there): "
              + "; ".join(read_json(sel).get("steps", [])) + ".")
    doc.images([figure(f"figures/selection_{png.stem}.png", png.read_bytes(),
                       f"Accuracy against yaw ({png.stem.removeprefix('yaw_').replace('_', ', ')}), bank unchanged")
                for png in sorted(folder.glob("yaw_*.png"))])


def read_fidelity_gap(path: str | Path) -> dict:
    """The fidelity-gap aggregates of ``scripts/fidelity_gap.py summary --json``, checked for the fields the report
    reads (a :class:`RunFormatError` naming the file and field, before anything is written)."""
    g = read_json(path)
    for keys in (("paper", "cat_acc"), ("paper", "seg_acc"), ("h1_categories", "ours", "cat_acc"),
                 ("h1_categories", "ours", "seg_acc"), ("h1_categories", "ours", "clouds"), ("runs",)):
        node = g
        for depth, k in enumerate(keys):
            if not isinstance(node, dict) or k not in node:
                raise RunFormatError(f"{path}: missing field {'.'.join(keys[:depth + 1])} "
                                     "(write it with scripts/fidelity_gap.py summary --json)")
            node = node[k]
    return g


def _fidelity_gap(doc: Doc, g: dict, source: str) -> None:
    """The fidelity gap (issue 17): each testable difference from the paper's setup as a question, from the
    aggregates of :func:`read_fidelity_gap`: how far it moves the fidelity mode's Pi1 numbers, against the gap to
    the paper. Every figure comes from the file; "reaches" means both of the paper's numbers."""
    paper, base, runs, h1 = g["paper"], g["h1_categories"]["ours"], g["runs"], g["h1_categories"]
    b_cat, b_seg = base["cat_acc"], base["seg_acc"]

    def row(hyp, what, clouds, cat, seg):
        return [hyp, what, str(clouds), fmt_acc(cat), fmt_acc(seg), fmt_diff(cat, b_cat), fmt_diff(seg, b_seg),
                "yes" if cat >= paper["cat_acc"] and seg >= paper["seg_acc"] else "no"]

    rows = [row("baseline", "our 15 categories (300 models), fold seed 0", base["clouds"], b_cat, b_seg)]
    swaps = h1.get("swaps", {})
    for key, label in (("cat_acc", "Cat."), ("seg_acc", "Segm.")):
        if swaps:
            name, best = max(swaps.items(), key=lambda kv: kv[1][key])
            rows.append(row("which categories", f"best single swap for {label}: {name}", best["clouds"],
                            best["cat_acc"], best["seg_acc"]))
    for group, what in (("h2_subsets_exact_full_folds", "19 per category, same folds"),
                        ("h2_subsets_exact_new_folds", "19 per category, new 4-fold split")):
        for name, r in sorted(g.get(group, {}).get("runs", {}).items()):
            rows.append(row("which models", f"{what} ({name})", r["clouds"], r["cat_acc"], r["seg_acc"]))
    hyp = {"radius": "surfel radius", "near": "near plane"}
    for name, r in sorted(runs.items()):
        kind = next((h for k, h in hyp.items() if name.startswith(k)), None)
        if kind is not None:
            rows.append(row(kind, f"{name}: {', '.join(r.get('overrides', []))}", r["clouds"], r["cat_acc"],
                            r["seg_acc"]))
    rows.append(["paper", "285 models of 15 unnamed categories", "285", fmt_acc(paper["cat_acc"]),
                 fmt_acc(paper["seg_acc"]), fmt_diff(paper["cat_acc"], b_cat), fmt_diff(paper["seg_acc"], b_seg),
                 ""])
    doc.h(2, "The fidelity gap: hypotheses tested")
    doc.p(f"Fidelity mode, PSB, Pi1, 4-fold CV (from `{source}`; method and discussion in the README beside "
          "it). Each row asks whether one difference from the paper's setup moves our numbers by the size of the "
          "gap; none of them selects a setting. \"Reaches\": both of the paper's numbers.")
    doc.table(["hypothesis", "run", "clouds", "Cat. (%)", "Segm. (%)", "Δ Cat.", "Δ Segm.", "reaches"], rows)
    every = h1.get("every_15_of_19")
    if every:
        doc.p(f"Every choice of 15 of the 19 PSB categories ({every['subsets']:,}): Cat. {fmt_acc(every['cat_min'])}"
              f" / {fmt_acc(every['cat_median'])} / {fmt_acc(every['cat_max'])} (min / median / max), Segm. "
              f"{fmt_acc(every['seg_min'])} / {fmt_acc(every['seg_median'])} / {fmt_acc(every['seg_max'])}; "
              f"{every['below_ours_cat']:,} below ours in Cat., {every['below_ours_seg']:,} in Segm.; reaching the "
              f"paper: {every['reach_paper_cat']} in Cat., {every['reach_paper_seg']} in Segm., "
              f"{every['reach_paper_both']} in both.")
    approx = g.get("h2_subsets_approx")
    if approx:
        c, s = approx["cat_acc"], approx["seg_acc"]
        doc.p(f"19 of 20 test clouds per category, banks unchanged ({approx['draws']:,} draws): Cat. "
              f"{fmt_acc(c['p05'])}-{fmt_acc(c['p95'])}, Segm. {fmt_acc(s['p05'])}-{fmt_acc(s['p95'])} (5-95 %).")
    near = g.get("near_check")
    if near:
        doc.p(f"Near plane: the nearest surfel centre over {near['clouds']} clouds and all views is at "
              f"{near['min_depth_m']:.4f} m ({near['cloud']}); the near plane at {near['near_m']} m "
              + ("clips it." if near["clipped_by_near"] else "clips nothing."))


def yaw_groups(rows: list[Row]) -> dict[str, list[Row]]:
    """Pose-robustness rows (``yaw_deg`` set) grouped by everything but the yaw, each group sorted by yaw."""
    groups: dict[str, list[Row]] = {}
    for r in rows:
        if r.yaw_deg is not None:
            groups.setdefault(group_label(r), []).append(r)
    for g in groups.values():
        g.sort(key=lambda r: r.yaw_deg)
    return groups


def _yaw_curves(doc: Doc, rows: list[Row], figure) -> None:
    """Accuracy against the yaw of the test clouds (issue 17's pose robustness): per group a table, its spread
    (best minus worst over the yaws run) and whether it stays within 2 points of its best, and one figure."""
    groups = yaw_groups(rows)
    if not groups:
        return
    doc.h(2, "Pose robustness: accuracy against yaw")
    doc.p("Every test cloud turned about the vertical axis by the yaw before it is rendered and cut (the bank "
          "unchanged: at 45 deg the views land on the bank's views again). Flat: every yaw within 2 points of the "
          "best, in both numbers. Time: the median per cloud each run measured, on the machine as it was loaded "
          "then (the runs shared it), so it differs between yaws by more than the method does.")
    for label, g in groups.items():
        doc.h(3, label)
        doc.table(["yaw (deg)", "Cat. (%)", "Segm. (%)", "clouds", "time per cloud (s)", "status"],
                  [[f"{r.yaw_deg:g}", fmt_acc(r.stats["cat_acc"]), fmt_acc(r.stats["seg_acc"]),
                    str(r.stats["n_clouds"]), fmt_time(r.stats["time_per_cloud_s"]), r.status()] for r in g])
        spread = {}
        for m in ("cat_acc", "seg_acc"):
            v = [r.stats[m] for r in g if r.stats[m] is not None]
            spread[m] = max(v) - min(v) if v else None
        if None not in spread.values():
            yaws = ", ".join(f"{r.yaw_deg:g}" for r in g)
            flat = all(v <= 2.0 for v in spread.values())
            doc.p(f"Spread over the yaws run ({yaws} deg): Cat. {spread['cat_acc']:.2f}, Segm. "
                  f"{spread['seg_acc']:.2f} points: {'flat' if flat else 'not flat'} within 2 points.")
    doc.images([figure("figures/yaw_curves.png", fig_yaw(groups),
                       "Accuracy against the yaw of the test clouds (band: 2 points below each line's best)")])


def worst_best(row: Row, n: int = 3) -> tuple[list[dict], list[dict], int, int]:
    """``(worst, best, clouds, wrong)``: of the test clouds of the first repetition (of the row's run with the
    lowest fold seed) put in their own category, the ``n`` with the lowest and the highest point accuracy, each
    ``{"name", "category", "predicted", "acc", "example"}`` (``example``: its saved labels,
    ``examples/<name>.npz``, or ``None``); ``clouds``: the clouds of that repetition; ``wrong``: how many of them
    were put in another category (segmented with that category's labels: wrong in kind)."""
    from bishtorch.eval.summary import _read_fold

    if not row.runs:
        return [], [], 0, 0
    run = min(row.runs, key=lambda r: (r.get("protocol") or {}).get("seeds", [0])[0])
    run_dir = Path(run["run_dir"])
    pool, clouds, wrong = [], 0, 0
    for path in sorted((run_dir / "folds").glob("r00_f*.json")):
        for c in _read_fold(path)["clouds"]:
            clouds += 1
            if c["predicted"] != c["category"]:
                wrong += 1
            elif c["num_points"]:
                npz = run_dir / "examples" / f"{c['name']}.npz"
                pool.append({"name": c["name"], "category": c["category"], "predicted": c["predicted"],
                             "acc": 100.0 * c["num_correct"] / c["num_points"],
                             "example": npz if npz.is_file() else None})
    pool.sort(key=lambda c: (c["acc"], c["name"]))
    k = min(n, len(pool) // 2)
    return pool[:k], pool[::-1][:k], clouds, wrong


def _worst_best(doc: Doc, rows: list[Row], figure, n: int = 3) -> None:
    """The worst and the best clouds of each named mode (rows beyond the paper): a table and, where their labels
    were saved, their pictures (PSB pictures: linked, not embedded)."""
    named = [r for r in rows if r.variant.get("beyond") and r.carried is None and not r.scan and r.yaw_deg is None]
    picked = [(r, *worst_best(r, n)) for r in named]
    picked = [p for p in picked if p[1]]
    if not picked:
        return
    doc.h(2, "Named mode: worst and best clouds")
    for r, worst, best, clouds, wrong in picked:
        doc.h(3, r.label)
        doc.p(f"First repetition: {clouds} test clouds, {wrong} of them put in another category (segmented with "
              "that category's labels, wrong in kind); of the others, the lowest and the highest point accuracy. "
              "Pictures where the run folder holds the cloud's labels (`examples/`, saved per "
              "`protocol.examples_per_category`; PSB-derived, so not in the kept records: build the report from the "
              "run's output folder to see them).")
        doc.table(["", "cloud", "category", "predicted", "Segm. (%)", "picture"],
                  [[kind, c["name"], c["category"], c["predicted"], fmt_acc(c["acc"]),
                    "below" if c["example"] else "–"] for kind, cs in (("worst", worst), ("best", best))
                   for c in cs])
        images = []
        for kind, cs in (("worst", worst), ("best", best)):
            exs = [(c["name"], ex) for c in cs if c["example"] is not None
                   if (ex := load_example(c["example"])) is not None]
            if exs:
                images.append(figure(f"figures/examples/{r.slug}/{kind}.png", fig_examples(exs),
                                     f"{r.label}: the {kind} {len(exs)}, ground truth | ours", embed=False))
        doc.images(images)
