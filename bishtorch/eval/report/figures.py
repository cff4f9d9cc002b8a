"""The report's figures (matplotlib, PNG bytes): per-category accuracy, confusion, times, examples, completeness."""


import numpy as np
from matplotlib.figure import Figure

from bishtorch.eval.report.collect import Paper, Row, _num
from bishtorch.viz import PALETTE, figure_png


def _png(fig: Figure) -> bytes:
    return figure_png(fig, bbox_inches="tight")



def _colour(i: int) -> np.ndarray:
    return PALETTE[i % len(PALETTE)] / 255.0



def fig_per_category(row: Row) -> bytes:
    per = row.per_category()
    cats = list(per)
    x = np.arange(len(cats))
    fig = Figure(figsize=(max(5.0, 0.55 * len(cats) + 1.5), 3.4))
    ax = fig.add_subplot()
    for j, (m, label) in enumerate((("cat_acc", "categorization"), ("seg_acc", "segmentation"))):
        vals = [per[c][m] if per[c][m] is not None else 0.0 for c in cats]
        ax.bar(x + (j - 0.5) * 0.4, vals, 0.4, label=label, color=_colour(j))
    ax.set_xticks(x, cats, rotation=45, ha="right")
    ax.set_ylim(0, 118)
    ax.set_yticks(range(0, 101, 20))
    ax.set_ylabel("accuracy (%)")
    ax.set_title(row.label, fontsize=9)
    ax.legend(fontsize=8, loc="upper center", ncol=2, frameon=False)
    return _png(fig)



def fig_confusion(row: Row) -> bytes:
    cats, m = row.confusion()
    n = len(cats)
    fig = Figure(figsize=(0.45 * n + 2.5, 0.45 * n + 2.0))
    ax = fig.add_subplot()
    im = ax.imshow(m, cmap="Blues")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    vmax = m.max() if m.size else 0
    for (t, p), v in np.ndenumerate(m):
        if v:
            ax.text(p, t, str(v), ha="center", va="center", fontsize=7, color="white" if v > vmax / 2 else "black")
    ax.set_xticks(range(n), cats, rotation=90, fontsize=7)
    ax.set_yticks(range(n), cats, fontsize=7)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(row.label, fontsize=9)
    return _png(fig)



def fig_times(rows: list[Row], paper: Paper) -> bytes:
    """Per row, stacked bars of mean stage times (sum = mean total), a dot at the median total, the paper's bar."""
    stages = list(dict.fromkeys(s for r in rows for s in r.stats["stage_means"]))
    fig = Figure(figsize=(max(5.0, 1.1 * len(rows) + 2), 3.8))
    ax = fig.add_subplot()
    labels, paper_labelled = [], False
    for i, row in enumerate(rows):
        st = row.stats
        bottom = 0.0
        for j, s in enumerate(stages):
            v = st["stage_means"].get(s, 0.0)
            ax.bar(i - 0.2, v, 0.4, bottom=bottom, color=_colour(j), label=s if i == 0 else None)
            bottom += v
        if st["time_per_cloud_s"] is not None:
            ax.plot(i - 0.2, st["time_per_cloud_s"], "k.", label="ours, median" if i == 0 else None)
        ref = paper.table2(row.dataset, row.params)
        if ref is not None:
            ax.bar(i + 0.2, ref["time_s"], 0.4, color="0.75", hatch="//", label=None if paper_labelled else "paper")
            paper_labelled = True
        labels.append(f"{row.params_label}\n{row.variant_label}".replace(" · ", "\n"))
    ax.set_xticks(range(len(rows)), labels, fontsize=6)
    ax.set_ylabel("time per cloud (s)")
    ax.legend(fontsize=7)
    return _png(fig)



def _project(points: np.ndarray, azim: float = 35.0, elev: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Orthographic view: screen ``[N, 2]`` and depth ``[N]`` (larger = nearer)."""
    p = points - points.mean(0)
    a, e = np.radians(azim), np.radians(elev)
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(e), -np.sin(e)], [0, np.sin(e), np.cos(e)]])
    q = p @ rz.T @ rx.T
    return q[:, [0, 2]], -q[:, 1]



def _label_colours(labels: np.ndarray) -> np.ndarray:
    out = np.full((len(labels), 3), 0.8)
    ok = labels >= 0
    out[ok] = PALETTE[labels[ok] % len(PALETTE)] / 255.0
    return out



def fig_examples(examples: list[tuple[str, dict]]) -> bytes:
    """Ground truth beside our labels for each ``(name, npz contents)``."""
    fig = Figure(figsize=(5.2 * len(examples), 2.8))
    for i, (name, ex) in enumerate(examples):
        xy, depth = _project(np.asarray(ex["points"], np.float64))
        order = np.argsort(depth)
        names = [str(s) for s in np.atleast_1d(ex["label_names"])]
        for j, (key, title) in enumerate((("gt", f"{name}: ground truth"),
                                          ("pred", f"ours (predicted {ex['predicted']})"))):
            ax = fig.add_subplot(1, 2 * len(examples), 2 * i + j + 1)
            labels = np.asarray(ex[key]).astype(np.int64)
            size = float(np.clip(3000.0 / max(len(order), 1), 0.5, 6.0))
            ax.scatter(xy[order, 0], xy[order, 1], s=size, c=_label_colours(labels[order]), linewidths=0)
            ax.set_aspect("equal")
            ax.axis("off")
            ax.set_title(title, fontsize=7)
            if key == "gt":
                present = sorted(set(np.asarray(ex["gt"]).tolist()) | set(np.asarray(ex["pred"]).tolist()))
                handles = [ax.scatter([], [], s=12, color=_colour(k), label=names[k] if k < len(names) else str(k))
                           for k in present if k >= 0]
                if handles:
                    ax.legend(handles=handles, fontsize=6, loc="upper center", bbox_to_anchor=(0.5, 0.0),
                              ncol=min(len(handles), 4), frameon=False)
    return _png(fig)



def _paper_fig11(paper: Paper) -> dict | None:
    """The paper's Fig. 11 values from the numbers file (``fig_11``: ``measure``, ``rows`` of ``completeness``,
    ``view_filter``, ``value``), or ``None`` when it has none."""
    f = paper.data.get("fig_11")
    if not isinstance(f, dict) or not f.get("rows"):
        return None
    return f



def fig_completeness(rows: list[Row], title: str, paper_fig: dict | None = None) -> bytes:
    """Seg. and cat. accuracy against scan completeness, filter on / off (error bars: std over repetitions); the
    paper's Fig. 11 values in a third panel when given."""
    n = 3 if paper_fig else 2
    fig = Figure(figsize=(4.2 * n, 3.4))
    panels = [("seg_acc", "segmentation accuracy (%)"), ("cat_acc", "categorization accuracy (%)")]
    for j, (m, ylabel) in enumerate(panels):
        ax = fig.add_subplot(1, n, j + 1)
        for k, flt in enumerate((False, True)):
            mine = [r for r in rows if bool(r.scan.get("view_filter")) == flt and r.scan.get("test_fraction")]
            pts = [(100 * r.scan["test_fraction"], r.stats[m], r.stats[m + "_std"] or 0.0) for r in mine
                   if r.stats[m] is not None]
            if pts:
                x, y, e = map(np.asarray, zip(*pts, strict=True))
                ax.errorbar(x + 1.5 * (k - 0.5), y, yerr=e, marker="o", capsize=3, color=_colour(k),  # side by side
                            label=f"viewpoint filter {'on' if flt else 'off'}")
        ax.set_xlabel("scan completeness (%)")
        ax.set_ylabel(ylabel)
        ax.set_xticks([25, 50, 75, 100])
        ax.set_xlim(15, 110)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if paper_fig:
        ax = fig.add_subplot(1, n, 3)
        for k, flt in enumerate((False, True)):
            pts = sorted((100 * float(r["completeness"]), float(r["value"])) for r in paper_fig["rows"]
                         if bool(r.get("view_filter")) == flt and _num(r.get("value")))
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(x, y, marker="s", ls="--", color=_colour(k), label=f"filter {'on' if flt else 'off'}")
        ax.set_xlabel("scan completeness (%)")
        ax.set_ylabel(str(paper_fig.get("measure", "value")))
        ax.set_xticks([25, 50, 75, 100])
        ax.set_title(f"paper, {paper_fig.get('source', 'Fig. 11')}", fontsize=8)
        ax.legend(fontsize=7)
    fig.subplots_adjust(wspace=0.35)
    fig.suptitle(title, fontsize=9)
    return _png(fig)



def fig_headline(items: list[tuple[str, float | None, float | None, float | None, float | None]]) -> bytes:
    """Headline bars: per item ``(label, cat ours, cat paper, segm ours, segm paper)``, ours solid, the paper's
    hatched, categorization left and segmentation right."""
    fig = Figure(figsize=(max(6.0, 1.25 * len(items) + 2.0), 3.4))
    axes = fig.subplots(1, 2, sharey=True)
    x = np.arange(len(items))
    for ax, (title, o, q) in zip(axes, (("categorization", 1, 2), ("segmentation", 3, 4)), strict=True):
        ours = [it[o] if _num(it[o]) else 0.0 for it in items]
        paper = [it[q] if _num(it[q]) else 0.0 for it in items]
        ax.bar(x - 0.2, ours, 0.4, color=_colour(0), label="ours")
        ax.bar(x + 0.2, paper, 0.4, color="0.75", hatch="//", label="paper")
        for i, v in enumerate(ours):
            if _num(items[i][o]):
                ax.text(i - 0.2, v + 1, f"{v:.0f}", ha="center", fontsize=7)
        ax.set_xticks(x, [it[0] for it in items], rotation=30, ha="right", fontsize=7)
        ax.set_ylim(0, 110)
        ax.set_title(f"{title} accuracy (%)", fontsize=9)
    axes[0].legend(fontsize=7, loc="lower left")
    return _png(fig)


def fig_yaw(groups: dict[str, list[Row]]) -> bytes:
    """Categorization and segmentation accuracy against the test clouds' yaw, one line per group (rows sorted by
    yaw); the band marks 2 points below each line's best; the legend below both panels."""
    fig = Figure(figsize=(9.0, 3.6 + 0.22 * len(groups)))
    axes = fig.subplots(1, 2)
    for ax, (m, title) in zip(axes, (("cat_acc", "categorization"), ("seg_acc", "segmentation")), strict=True):
        lo, hi = 100.0, 0.0
        for i, (label, rows) in enumerate(groups.items()):
            pts = [(r.yaw_deg, r.stats[m]) for r in rows if _num(r.stats[m])]
            if not pts:
                continue
            x, y = map(np.asarray, zip(*pts, strict=True))
            ax.plot(x, y, marker="o", color=_colour(i), label=label if m == "cat_acc" else None)
            ax.axhspan(y.max() - 2.0, y.max(), color=_colour(i), alpha=0.12, lw=0)
            lo, hi = min(lo, float(y.min())), max(hi, float(y.max()))
        if hi >= lo:
            ax.set_ylim(max(0.0, min(lo - 3.0, hi - 10.0)), min(101.0, hi + 2.0))   # at least a 10-point span
        ax.set_xlabel("yaw of the test clouds (deg)")
        ax.set_ylabel(f"{title} accuracy (%)")
        ax.set_xticks(range(0, 50, 5))
        ax.grid(alpha=0.3)
    fig.legend(loc="lower center", fontsize=7, ncol=1, frameon=False)
    fig.subplots_adjust(wspace=0.3, bottom=0.2 + 0.06 * len(groups))
    return _png(fig)
