"""Report pieces of the grasping trials (:mod:`bishtorch.eval.trials`): Fig. 11, Fig. 12 and Table IV, with the
variants beyond the paper (OMPL and a planning budget, look-again views, grasp refinement) beside the paper's
pipeline, and the physics (MuJoCo) success column beside the geometric one.

Each function takes the trials summary (the dict of ``summary.json`` or its path; summaries written before the
variants existed have only ``filter`` / ``no_filter``). Paper values are shown where ``experiments/paper_results.json``
has them (Table IV's phase times; its ``trials`` block: what the text of Sec. IV-B says of Fig. 11, that only three
grasps failed with the filter, i.e. 21 of 24 at the full scan); Fig. 11 and Fig. 12 are plots whose bar
values the paper does not give, so they are drawn beside ours only if a ``fig_11`` / ``fig_12`` entry is ever added
to that file (``{"filter": {"25": n, ...}, "no_filter": {...}}`` and ``{"filter": {"25": {cause: n}}, ...}``).
"""

from pathlib import Path

from bishtorch.paths import REPO_ROOT
from bishtorch.provenance import read_json

__all__ = ["load_summary", "paper_results", "plot_fig11", "plot_fig12", "table_iv_markdown", "table_iv_rows",
           "TABLE_IV_PHASES", "paper_text", "variants", "success_rows", "failure_rows", "additions_rows"]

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


def paper_text(paper: dict | None = None) -> dict:
    """What the paper's text gives of Fig. 11: the ``trials`` block of ``paper`` (default: the numbers file),
    ``{"successes": {setting: {level: n}}, "label": ..., "source": ...}``; ``{}`` when absent."""
    return (paper_results() if paper is None else paper).get("trials", {})


def variants(summary) -> list[tuple[str, str]]:
    """``(key, name)`` of the summary's variants, in order (old summaries: filter on / off)."""
    s = load_summary(summary)
    names = dict(SETTINGS) | s.get("variant_names", {})
    return [(k, names.get(k, k)) for k in s.get("variants", [k for k, _ in SETTINGS]) if k in s["successes"]]


def success_rows(summary, paper: dict | None = None) -> tuple[list[str], list[list[str]]]:
    """Successes per variant and level, geometric with the physics check in brackets, and the paper's where its
    text gives them (:func:`paper_text`): ``(header, rows)``."""
    s = load_summary(summary)
    text = paper_text(paper)
    phys = s.get("physics_successes", {})
    rows = []
    for key, name in variants(s):
        rows.append([name, *(str(s["successes"][key][lv]) + (f" [{phys[key][lv]}]" if key in phys else "")
                             for lv in s["levels"])])
    for key, name in SETTINGS:
        if key in text.get("successes", {}):
            rows.append([f"paper, {name} ({text.get('label', 'text')})",
                         *(str(text["successes"][key].get(lv, "-")) for lv in s["levels"])])
    return [f"successes (of {s['trials']}) [physics]", *(f"{lv} %" for lv in s["levels"])], rows


def failure_rows(summary) -> tuple[list[str], list[list[str]]]:
    """Failures by first cause per variant and level (the motion-planning ones with the planner's statuses) and
    the physics failures of the planned grasps: ``(header, rows)``, one row per variant and level."""
    s = load_summary(summary)
    rows = []
    for key, name in variants(s):
        for lv in s["levels"]:
            by = s["failures"][key][lv]
            st = s.get("plan_status", {}).get(key, {}).get(lv, {})
            causes = ", ".join(f"{c} {n}" + (f" ({', '.join(f'{k}: {m}' for k, m in st.items())})"
                                             if c == "motion planning" and st else "")
                               for c, n in by.items() if n) or "none"
            pf = s.get("physics_failures", {}).get(key, {}).get(lv)
            phys = "-" if pf is None else (", ".join(f"{c} {n}" for c, n in sorted(pf.items())) or "none")
            rows.append([name, f"{lv} %", causes, phys])
    return ["variant", "level", "failures by first cause", "physics: failures (planned grasps) and unplanned"], rows


def additions_rows(summary) -> tuple[list[str], list[list[str]]]:
    """What look-again and refinement did and cost, per variant and level: ``(header, rows)``."""
    s = load_summary(summary)
    la, ref = s.get("look_again", {}), s.get("refine", {})
    rows = []
    for key, name in variants(s):
        for lv in s["levels"]:
            a, r = la.get(key, {}).get(lv), ref.get(key, {}).get(lv)
            if not a or (not a["triggered"] and not (r and r["runs"])):
                continue
            rows.append([name, f"{lv} %", str(a["triggered"]), str(a["views"]), str(a["succeeded_after_views"]),
                         str(a["no_view"]),
                         "-" if not r or not r["runs"] else f"{r['runs']} / {r['rescued']} [{r['physics_rescued']}]"])
    return ["variant", "level", "looked again", "views taken", "successes after views", "no reachable view",
            "refined / rescued [physics]"], rows


def _cost(t: dict | None) -> str:
    return "-" if not t or not t.get("n") else (f"{t['mean_s']:.2f} ± {t['std_s']:.2f} (median {t['median_s']:.2f}, "
                                                 f"max {t['max_s']:.1f}, n={t['n']})")


def plot_fig11(summary, out: str | Path, paper: dict | None = None) -> Path:
    """Successful grasps vs scan completeness per variant (paper Fig. 11), geometric (left) and in physics
    (right, when the summary has the physics column) -> PNG ``out``."""
    from bishtorch.viz import pyplot

    plt = pyplot()
    s = load_summary(summary)
    paper = paper_results() if paper is None else paper
    ref = paper.get("fig_11")
    levels, vs = s["levels"], variants(s)
    panels = [("geometric (closing region)", s["successes"])]
    if s.get("physics_successes"):
        panels.append(("physics (MuJoCo lift)", s["physics_successes"]))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels) + 2.5, 3.8), squeeze=False, sharey=True)
    n_series = len(vs) + (2 if ref else 0)
    w = 0.8 / n_series
    x = list(range(len(levels)))
    for ax, (title, succ) in zip(axes[0], panels, strict=True):
        k = 0
        for key, name in vs:
            ax.bar([i + (k - (n_series - 1) / 2) * w for i in x], [succ.get(key, {}).get(lv, 0) for lv in levels],
                   w, label=f"ours, {name}")
            k += 1
        if ref:
            for key, name in SETTINGS:
                vals = [ref.get(key, {}).get(lv, 0) for lv in levels]
                ax.bar([i + (k - (n_series - 1) / 2) * w for i in x], vals, w, label=f"paper, {name}", hatch="//",
                       alpha=0.6)
                k += 1
        said = paper_text(paper).get("successes", {}).get("filter", {})
        if "100" in levels and "100" in said:
            ax.axhline(said["100"], color="k", ls=":", lw=1,
                       label="paper, filter on, 100 % (text)")
        ax.set_xticks(x, [f"{lv}%" for lv in levels])
        ax.set_xlabel("scan completeness")
        ax.set_title(title)
        ax.set_ylim(0, max(1, s["trials"]))
    axes[0][0].set_ylabel(f"successful grasps (of {s['trials']})")
    axes[0][-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle("Successful grasps vs scan completeness (Fig. 11)")
    return _save(fig, out)


def plot_fig12(summary, out: str | Path, paper: dict | None = None) -> Path:
    """Failures by first cause vs scan completeness, stacked bars, one panel per variant (paper Fig. 12: filter on
    left, off right; then the additions)."""
    from bishtorch.viz import pyplot

    plt = pyplot()
    s = load_summary(summary)
    paper = paper_results() if paper is None else paper
    ref = paper.get("fig_12")
    levels, causes = s["levels"], s["causes"]
    vs = variants(s)
    rows = [("ours", s["failures"], vs)] + ([("paper", ref, list(SETTINGS))] if ref else [])
    ncol = max(len(r[2]) for r in rows)
    fig, axes = plt.subplots(len(rows), ncol, figsize=(3.2 * ncol, 3.4 * len(rows)), squeeze=False, sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for r, (who, fails, settings) in enumerate(rows):
        for c in range(ncol):
            ax = axes[r][c]
            if c >= len(settings):
                ax.axis("off")
                continue
            key, name = settings[c]
            bottom = [0] * len(levels)
            for j, cause in enumerate(causes):
                vals = [fails.get(key, {}).get(lv, {}).get(cause, 0) for lv in levels]
                ax.bar(range(len(levels)), vals, 0.6, bottom=bottom, label=cause, color=colors[j % len(colors)])
                bottom = [b + v for b, v in zip(bottom, vals, strict=True)]
            ax.set_xticks(range(len(levels)), [f"{lv}%" for lv in levels])
            ax.set_title(f"{who}: {name}", fontsize=9)
            ax.set_xlabel("scan completeness")
            if c == 0:
                ax.set_ylabel("failed trials")
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Grasping failures by first cause (Fig. 12)")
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
    """Table IV as ``(header, rows, note)``: our time per phase (mean +- std over the ``filter`` task runs: the
    paper's pipeline) beside the paper's (``paper_results.json`` ``table_iv``; rows it lacks show ``-``); with the
    additions (``times_by_variant``), a column of the last variant (mean +- std, median, max) and rows for the
    look-again views and the refinement."""
    s = load_summary(summary)
    paper = paper_results() if paper is None else paper
    ref = {row["phase"]: row for row in paper.get("table_iv", {}).get("rows", [])}
    by = s.get("times_by_variant", {})
    last = [(k, n) for k, n in variants(s) if k not in dict(SETTINGS)][-1:]
    rows = []
    for key, name in TABLE_IV_PHASES:
        t = s["times"].get(key, {})
        ours = f"{t['mean_s']:.2f} ± {t['std_s']:.2f}" if t.get("n") else "-"
        p = ref.get(name)
        theirs = f"{p['mean_s']:.2f} ± {p['std_s']:.2f}" if p else "-"
        rows.append([name, ours, *([_cost(by.get(last[0][0], {}).get(key))] if last else []), theirs])
    if last:
        v = last[0][0]
        rows.append(["Look-again views (runs that looked again)", "-", _cost(s.get("look_again_seconds", {}).get(v)),
                     "-"])
        rows.append(["Grasp refinement (runs that refined)", "-", _cost(s.get("refine_seconds", {}).get(v)), "-"])
    n = s["times"].get("grasp_planning", {}).get("n", 0)
    note = (f"Ours: {n} task runs of the paper's pipeline with the viewpoint-aware filter on ({s['trials']} "
            f"simulated trials x {len(s['levels'])} completeness levels; a run stopped before a phase does not "
            "count for it)"
            + (f"; beside it the runs with every addition ({last[0][1]}), where motion planning is cut by the "
               "planning budget and look-again / refinement are timed apart" if last else "")
            + ". Paper: four real-robot experiments (i7-6700, GTX 980 Ti); its grasp and motion planners are GPD "
            "and MoveIt.")
    header = ["Phase", "ours (s)", *([f"ours, {last[0][1]} (s)"] if last else []), "paper (s)"]
    return header, rows, note


def table_iv_markdown(summary, paper: dict | None = None) -> str:
    """Markdown of :func:`table_iv_rows`."""
    header, rows, note = table_iv_rows(summary, paper)
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join([*lines, "", note])
