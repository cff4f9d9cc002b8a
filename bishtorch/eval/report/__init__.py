"""The comparison report: experiment runs beside the paper's Tables II and III (Markdown, HTML, figures, JSON).

:func:`write_report` groups the runs into rows (one per table, dataset, method, parameter set and variant:
mode, fusion, categorize, orientation; runs of the same row are pooled over their repetitions), and writes to
``out_dir``: ``results.json`` (the rows), ``report.md``, a self-contained ``report.html`` (figures embedded as
base64), ``figures/*.png`` and ``figures/examples/**.png`` (segmented example clouds; pictures of PSB models,
research-only data: linked, not embedded, and meant to stay out of the repository).

Runs on the simulated RD-like dataset (``dataset.source == "rd_sim"``) are matched to the paper's RD rows but
labelled as simulated everywhere (:data:`SIMULATED`). Runs of the completeness protocol (``protocol.test_fraction`` /
``protocol.view_filter`` in ``run.json``) form one row per scan level and filter setting and feed the section
"Segmentation accuracy vs scan completeness"; the paper's Fig. 11 values are drawn beside ours only when the numbers
file has a ``fig_11`` block.

Every number comes from the run folders or from the paper's numbers file (``experiments/paper_results.json``).
"""

import re
from collections.abc import Callable, Sequence
from pathlib import Path

from bishtorch.eval.report.beyond import _fidelity_gap, _selection, _worst_best, _yaw_curves, read_fidelity_gap
from bishtorch.eval.report.collect import (
    COMPLETENESS_TITLE,
    DEFAULT_OUT,
    DEFAULT_PAPER,
    DEFAULT_TITLE,
    EXAMPLES_NOTE,
    SIMULATED,
    Paper,
    Row,
    _load_examples,
    _params_label,
    _params_name,
    _rel,
    carried_rows,
    find_runs,
    fmt_acc,
    fmt_diff,
    fmt_time,
    group_runs,
)
from bishtorch.eval.report.document import Doc, Image
from bishtorch.eval.report.figures import fig_confusion, fig_examples, fig_per_category, fig_times
from bishtorch.eval.report.sections import (
    _all_rows,
    _completeness,
    _header,
    _headline,
    _is_main,
    _results_rows,
    _settings,
    _table2,
    _table3,
    _training_curves,
    _trials,
    _write_bytes,
)
from bishtorch.eval.summary import load_run
from bishtorch.provenance import read_json, write_json

__all__ = ["DEFAULT_OUT", "DEFAULT_PAPER", "DEFAULT_TITLE", "EXAMPLES_NOTE", "SIMULATED", "COMPLETENESS_TITLE", "Doc",
           "Paper", "Row", "find_runs", "fmt_acc", "fmt_diff", "fmt_time", "group_runs", "write_report"]


def write_report(run_dirs: Sequence[str | Path], out_dir: str | Path = DEFAULT_OUT,
                 paper_path: str | Path = DEFAULT_PAPER, title: str = DEFAULT_TITLE,
                 examples_per_category: int = 2, log: Callable[[str], None] | None = print,
                 trials: str | Path | None = None, carry: str | Path | None = None,
                 selection: str | Path | None = None, fidelity_gap: str | Path | None = None) -> list[Path]:
    """Write the report of ``run_dirs`` (run folders, or folders / globs holding them) into ``out_dir``.

    ``trials``: a grasping-trials ``summary.json`` (:mod:`bishtorch.eval.trials`) for Fig. 11, Fig. 12 and Table IV.
    ``carry``: an earlier report's ``results.json``; its rows that no run of ``run_dirs`` replaces are kept, marked
    carried (:func:`~bishtorch.eval.report.collect.carried_rows`), so that a report can be rebuilt when some of
    its run folders are gone. ``selection``: a selection-protocol folder (``scripts/selection.py``: ``ablation.json``,
    ``selection.json``, ``yaw_*.png``) for the section beyond the paper. ``fidelity_gap``: the fidelity-gap
    aggregates (``scripts/fidelity_gap.py summary --json``) for the hypotheses table.

    PNG files left in ``out_dir/figures`` by a previous report are removed first. Summaries are read from each
    run's ``summary.json`` or (re)computed and written there (:func:`bishtorch.eval.summary.load_run`).

    Returns:
        the files written (one ``log`` line each).

    Raises:
        FileNotFoundError: no run folder found.
        RunFormatError: a malformed ``run.json`` or fold file (the message names the file and field).
    """
    out_dir = Path(out_dir)
    paper = Paper(read_json(paper_path))
    runs = [load_run(d) for d in find_runs(run_dirs)]
    rows = group_runs(runs)
    if carry is not None:           # read before anything is written: carrying the report's own results.json
        rows += carried_rows(read_json(carry), rows, _rel(carry))
    if not rows:
        raise FileNotFoundError("no run folder found")
    trials_summary = None if trials is None else read_json(trials)
    gap = None if fidelity_gap is None else read_fidelity_gap(fidelity_gap)
    written: list[Path] = []

    def emit(path: Path) -> Path:
        written.append(path)
        if log is not None:
            log(f"wrote {_rel(path)}")
        return path

    fig_dir = out_dir / "figures"
    carried = (fig_dir / f"{kind}_{r.slug}.png" for r in rows if r.carried is not None
               for kind in ("per_category", "confusion"))
    kept = {path: path.read_bytes() for path in carried if path.is_file()}   # a carried row's pictures
    for old in [*fig_dir.glob("*.png"), *(fig_dir / "examples").rglob("*.png")]:
        old.unlink()  # figures of a previous report
    results = _results_rows(rows, paper)

    def figure(rel: str, png: bytes, caption: str, embed: bool = True) -> Image:
        emit(_write_bytes(out_dir / rel, png))
        return Image(rel, png, caption, embed)

    doc = Doc()
    doc.h(1, title)
    _header(doc, rows, runs, paper)
    _headline(doc, rows, paper, trials_summary, figure)
    with doc.details("Run settings and differences from the paper's setting"):
        _settings(doc, rows, runs, paper)
    _table2(doc, rows, paper)
    _table3(doc, rows, paper)
    _training_curves(doc, rows, figure)
    _completeness(doc, rows, paper, figure)
    _all_rows(doc, results)

    def picture(kind: str, r: Row, make: Callable[[Row], bytes], caption: str) -> Image | None:
        """A row's figure; a carried row's as the earlier report drew it from its runs, if still there."""
        rel = f"figures/{kind}_{r.slug}.png"
        if r.carried is None:
            return figure(rel, make(r), caption)
        png = kept.get(out_dir / rel)
        return None if png is None else figure(rel, png, caption + " (carried: drawn by the earlier report)")

    doc.h(2, "Per-category accuracy")
    doc.images([im for r in rows if (r.per_category() or r.carried is not None) and not r.scan and r.yaw_deg is None
                if (im := picture("per_category", r, fig_per_category,
                                  f"{r.label}: categorization and segmentation accuracy per category"))])
    doc.h(2, "Confusion matrices")
    doc.p("Rows: true category, columns: predicted; counts summed over repetitions.")
    doc.images([im for r in rows if _is_main(r) and r.stats["n_clouds"]
                if (im := picture("confusion", r, fig_confusion, f"Confusion, {r.label}"))])
    doc.h(2, "Time per cloud")
    timed = [r for r in rows if r.table == "II" and r.stats["stage_means"]]
    timed = timed or [r for r in rows if r.stats["stage_means"]]
    if timed:
        hw = paper.data.get("hardware", {})
        ours_hw = "; ".join(dict.fromkeys(d for r in timed for d in r.devices()))
        doc.p("Bars: mean time of each stage (their sum is the mean time per cloud); dot: median time per cloud; "
              f"hatched: the paper's time per cloud (Table II). Ours on: {ours_hw}; the paper's on "
              f"{hw.get('cpu', '?')} with {hw.get('gpu', '?')}.")
        doc.images([figure("figures/time_per_cloud.png", fig_times(timed, paper), "Time per cloud, ours vs paper")])
    t4 = paper.data.get("table_iv", {})
    t4_rows = [r for r in t4.get("rows", []) if "BiSH-PA" in r.get("phase", "")]
    for r in t4_rows:
        doc.p(f"Paper, {t4.get('source', 'Table IV')}: {r['phase']} {fmt_time(r['mean_s'])} ± "
              f"{fmt_time(r['std_s'])} s ({t4.get('title', '')}).")

    _yaw_curves(doc, rows, figure)
    if examples_per_category > 0:
        _worst_best(doc, rows, figure)
    if trials is not None:
        _trials(doc, trials_summary, trials, paper, figure)
    if selection is not None:
        _selection(doc, selection, figure)
    if gap is not None:
        _fidelity_gap(doc, gap, _rel(fidelity_gap))

    if examples_per_category > 0:
        ex_images = []
        for r in rows:
            if not _is_main(r):
                continue
            for cat, exs in _load_examples(r, examples_per_category).items():
                ex_images.append(figure(
                    f"figures/examples/{r.slug}/{re.sub(r'[^A-Za-z0-9]+', '-', cat)}.png", fig_examples(exs),
                    f"{r.label}, {cat}: ground truth | ours", embed=False))
        if ex_images:
            doc.h(2, "Segmented examples")
            doc.p(f"Ground truth beside our final labels. Linked, not embedded: {EXAMPLES_NOTE} "
                  "(`figures/examples/`).")
            doc.images(ex_images)

    doc.h(2, "Runs")
    doc.table(["run", "table", "method", "params", "status", "folds", "wall (s)", "device", "started (UTC)"],
              [[_rel(r["run_dir"]), r["table"], r["method"], _params_label(_params_name(r)), str(r.get("status", "?")),
                f"{r['summary']['folds_done']}/{r['summary']['folds_expected']}"
                + ("" if r["summary"]["complete"] else " (partial)"),
                fmt_time(r.get("wall_s")), str((r.get("meta") or {}).get("device_name", "?")),
                str((r.get("meta") or {}).get("time_utc", "?"))] for r in runs])

    emit(write_json(out_dir / "results.json", results))
    emit(_write_bytes(out_dir / "report.md", doc.markdown().encode()))
    emit(_write_bytes(out_dir / "report.html", doc.html(title).encode()))
    return written
