"""Report pieces of the grasping trials (:mod:`bishtorch.eval.trials`): Fig. 11, Fig. 12 and Table IV.

Each function takes the trials summary (the dict of ``summary.json`` or its path). Paper values are shown only
where ``experiments/paper_results.json`` has them: Table IV's phase times are there; Fig. 11 and Fig. 12 are
plots whose bar values the paper's text does not give, so they are drawn beside ours only if a ``fig_11`` /
``fig_12`` entry is ever added to that file (``{"filter": {"25": n, ...}, "no_filter": {...}}`` and
``{"filter": {"25": {cause: n}}, ...}``).
"""

from pathlib import Path

from bishtorch.paths import REPO_ROOT
from bishtorch.provenance import read_json

__all__ = ["load_summary", "paper_results", "plot_fig11", "plot_fig12", "table_iv_markdown", "table_iv_rows",
           "TABLE_IV_PHASES"]

PAPER_RESULTS = REPO_ROOT / "experiments" / "paper_results.json"
# (our phase key, the paper's Table IV row name)
TABLE_IV_PHASES = (("cluster_extraction", "Object cluster extraction"), ("filter", "Viewpoint-aware filter"),
                   ("classification_segmentation", "Classification and segmentation (BiSH-PA)"),
                   ("grasp_planning", "Grasp planning (GPD)"), ("motion_planning", "Motion planning (MoveIt)"))
SETTINGS = (("filter", "filter on"), ("no_filter", "filter off"))


def load_summary(summary) -> dict:
    """A summary dict, or read it from a ``summary.json`` path."""
    return summary if isinstance(summary, dict) else read_json(Path(summary))


def paper_results(path: str | Path = PAPER_RESULTS) -> dict:
    """``experiments/paper_results.json`` (``{}`` when absent)."""
    p = Path(path)
    return read_json(p) if p.is_file() else {}


def plot_fig11(summary, out: str | Path, paper: dict | None = None) -> Path:
    """Successful grasps vs scan completeness, filter on / off (paper Fig. 11) -> PNG ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = load_summary(summary)
    paper = paper_results() if paper is None else paper
    ref = paper.get("fig_11")
    levels = s["levels"]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    n_series = 2 + (2 if ref else 0)
    w = 0.8 / n_series
    x = list(range(len(levels)))
    k = 0
    for key, name in SETTINGS:
        ax.bar([i + (k - (n_series - 1) / 2) * w for i in x], [s["successes"][key].get(lv, 0) for lv in levels], w,
               label=f"ours, {name}")
        k += 1
    if ref:
        for key, name in SETTINGS:
            vals = [ref.get(key, {}).get(lv, 0) for lv in levels]
            ax.bar([i + (k - (n_series - 1) / 2) * w for i in x], vals, w, label=f"paper, {name}", hatch="//",
                   alpha=0.6)
            k += 1
    ax.set_xticks(x, [f"{lv}%" for lv in levels])
    ax.set_xlabel("scan completeness")
    ax.set_ylabel(f"successful grasps (of {s['trials']})")
    ax.set_ylim(0, max(1, s["trials"]))
    ax.set_title("Successful grasps vs scan completeness (Fig. 11)")
    ax.legend(fontsize=8)
    return _save(fig, out)


def plot_fig12(summary, out: str | Path, paper: dict | None = None) -> Path:
    """Failures by cause vs scan completeness, stacked bars, filter on (left) and off (right) (Fig. 12)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = load_summary(summary)
    paper = paper_results() if paper is None else paper
    ref = paper.get("fig_12")
    levels, causes = s["levels"], s["causes"]
    rows = [("ours", s["failures"])] + ([("paper", ref)] if ref else [])
    fig, axes = plt.subplots(len(rows), 2, figsize=(9, 3.4 * len(rows)), squeeze=False, sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for r, (who, fails) in enumerate(rows):
        for c, (key, name) in enumerate(SETTINGS):
            ax = axes[r][c]
            bottom = [0] * len(levels)
            for j, cause in enumerate(causes):
                vals = [fails.get(key, {}).get(lv, {}).get(cause, 0) for lv in levels]
                ax.bar(range(len(levels)), vals, 0.6, bottom=bottom, label=cause, color=colors[j % len(colors)])
                bottom = [b + v for b, v in zip(bottom, vals, strict=True)]
            ax.set_xticks(range(len(levels)), [f"{lv}%" for lv in levels])
            ax.set_title(f"{who}: {name}")
            ax.set_xlabel("scan completeness")
            if c == 0:
                ax.set_ylabel("failed trials")
    axes[0][1].legend(fontsize=8)
    fig.suptitle("Grasping failures by cause (Fig. 12)")
    return _save(fig, out)


def _save(fig, out: str | Path) -> Path:
    """Lay out, write ``out`` (PNG, 120 dpi, parent folders made) and close ``fig``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def table_iv_rows(summary, paper: dict | None = None) -> tuple[list[str], list[list[str]], str]:
    """Table IV as ``(header, rows, note)``: our time per phase (mean +- std over the filter-on task runs) beside
    the paper's (``paper_results.json`` ``table_iv``; rows it lacks show ``-``)."""
    s = load_summary(summary)
    paper = paper_results() if paper is None else paper
    ref = {row["phase"]: row for row in paper.get("table_iv", {}).get("rows", [])}
    rows = []
    for key, name in TABLE_IV_PHASES:
        t = s["times"].get(key, {})
        ours = f"{t['mean_s']:.2f} ± {t['std_s']:.2f}" if t.get("n") else "-"
        p = ref.get(name)
        theirs = f"{p['mean_s']:.2f} ± {p['std_s']:.2f}" if p else "-"
        rows.append([name, ours, theirs])
    n = s["times"].get("grasp_planning", {}).get("n", 0)
    note = (f"Ours: {n} task runs with the viewpoint-aware filter on ({s['trials']} simulated trials x "
            f"{len(s['levels'])} completeness levels; a run stopped before a phase does not count for it). "
            "Paper: four real-robot experiments (i7-6700, GTX 980 Ti); its grasp and motion planners are GPD "
            "and MoveIt.")
    return ["Phase", "ours (s)", "paper (s)"], rows, note


def table_iv_markdown(summary, paper: dict | None = None) -> str:
    """Markdown of :func:`table_iv_rows`."""
    header, rows, note = table_iv_rows(summary, paper)
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join([*lines, "", note])
