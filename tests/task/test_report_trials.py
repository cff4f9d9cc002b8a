"""Report pieces of the grasping trials: Fig. 11 / Fig. 12 PNGs and Table IV Markdown from a summary."""

import json

from bishtorch.eval.report_trials import paper_results, plot_fig11, plot_fig12, table_iv_markdown
from bishtorch.task import CAUSES, PHASES

LEVELS = ["25", "50", "75", "100"]


def _summary():
    fails = {s: {lv: {c: (i + j) % 2 for j, c in enumerate(CAUSES)} for i, lv in enumerate(LEVELS)}
             for s in ("filter", "no_filter")}
    return {"trials": 4, "levels": LEVELS, "causes": list(CAUSES),
            "successes": {"filter": dict(zip(LEVELS, [1, 2, 3, 4], strict=True)),
                          "no_filter": dict(zip(LEVELS, [0, 1, 2, 3], strict=True))},
            "failures": fails, "times": {p: {"mean_s": 0.5 + i, "std_s": 0.1, "n": 16} for i, p in enumerate(PHASES)},
            "bank_source": ["test"]}


def test_figures_written(tmp_path):
    s = _summary()
    f11 = plot_fig11(s, tmp_path / "fig11.png", paper={})
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(s))
    f12 = plot_fig12(path, tmp_path / "fig12.png", paper={})            # from a file, too
    for f in (f11, f12):
        assert f.is_file() and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 5000
    # with paper values present, the paper's bars are drawn too (a different picture)
    ref = {"fig_11": {"filter": {"25": 1}, "no_filter": {"100": 2}}}
    f11b = plot_fig11(s, tmp_path / "fig11_paper.png", paper=ref)
    assert f11b.read_bytes() != f11.read_bytes()


def test_table_iv_has_paper_values():
    paper = paper_results()
    rows = {r["phase"]: r["mean_s"] for r in paper["table_iv"]["rows"]}
    assert [rows[k] for k in ("Object cluster extraction", "Viewpoint-aware filter",
                              "Classification and segmentation (BiSH-PA)", "Grasp planning (GPD)",
                              "Motion planning (MoveIt)")] == [8.35, 0.01, 6.41, 11.14, 10.58]
    md = table_iv_markdown(_summary())
    lines = md.splitlines()
    assert lines[0].startswith("| Phase |") and len([ln for ln in lines if ln.startswith("| ")]) == 2 + len(PHASES)
    assert "| Object cluster extraction | 0.50 ± 0.10 | 8.35 ± 1.34 |" in md
    assert "| Motion planning (MoveIt) | 4.50 ± 0.10 | 10.58 ± 3.98 |" in md
    # without paper values the paper column is '-'
    assert "| Grasp planning (GPD) | 3.50 ± 0.10 | - |" in table_iv_markdown(_summary(), paper={})


def test_report_has_the_trials_section(tmp_path):
    from bishtorch.eval.report import write_report
    from tests.eval import make_run

    make_run(tmp_path / "runs", "pi1")
    s = {**_summary(), "setup": {"camera": "640 x 480", "scan_poses": 16, "r_octree_m": 0.02, "max_grasps": 40}}
    path = tmp_path / "trials" / "summary.json"
    path.parent.mkdir()
    path.write_text(json.dumps(s))
    files = write_report([tmp_path / "runs"], tmp_path / "report", log=None, trials=path)
    md = (tmp_path / "report" / "report.md").read_text()
    assert "## Grasping trials (Fig. 11, Fig. 12, Table IV)" in md
    assert "Camera 640 x 480 px, 16 scan poses, R_octree 2 cm, up to 40 candidates" in md
    assert "| filter on | 1 | 2 | 3 | 4 |" in md and "| filter off | 0 | 1 | 2 | 3 |" in md
    assert "| Object cluster extraction | 0.50 ± 0.10 | 8.35 ± 1.34 |" in md       # ours beside Table IV
    assert {"trials_fig11.png", "trials_fig12.png"} <= {f.name for f in files}
    head = md.split("## At a glance", 1)[1].split("<details>", 1)[0]             # the trials on the first screen
    assert "| Grasping trials, 100 % scan, filter on (successes of 4) | 4 | 21 |" in head
    assert "| Grasping trials, 100 % scan, filter off (successes of 4) | 3 | – |" in head


def _row(variant, level, success, cause=None, status="", physics=None, ev=None, secs=None):
    return {"variant": variant, "filter": variant != "no_filter", "level": level, "fraction": int(level) / 100,
            "success": success, "cause": cause, "planned": physics is not None, "plan_status": status,
            "evaluation": ev or {}, "seconds": {"grasp_planning": 0.2, "motion_planning": 1.0, **(secs or {})},
            **({"physics": physics} if physics is not None else {})}


def test_report_of_the_variants_from_trial_files(tmp_path):
    """A small trials folder (one trial, two levels, four variants) -> summarize -> the report's trials section."""
    from bishtorch.eval.report import write_report
    from bishtorch.eval.trials import summarize
    from bishtorch.provenance import write_json
    from tests.eval import make_run

    ok = {"success": True, "cause": "success"}
    dropped = {"success": False, "cause": "object not lifted"}
    view = {"reason": "grasps blocked", "choose_s": 0.15, "scan_s": 0.1}
    rows = [_row("filter", "50", False, "motion planning", "planning budget exhausted"),
            _row("filter", "100", True, physics=ok),
            _row("no_filter", "50", False, "segmentation", physics=dropped),
            _row("no_filter", "100", True, physics=dropped),
            _row("look_again", "50", True, physics=ok, secs={"look_again": 3.0},
                 ev={"look_again": {"views": [view], "stopped": "planned", "reason_first": "grasps blocked"}}),
            _row("look_again", "100", True, physics=ok, ev={"reused_from": "ompl_budget"}),
            _row("refine", "50", True, physics=ok, secs={"refinement": 2.0},
                 ev={"refine": {"seconds": 2.0}, "refined": True,
                     "look_again": {"views": [], "stopped": "planned", "reason_first": ""}}),
            _row("refine", "100", True, physics=ok, ev={"reused_from": "look_again"})]
    rec = {"spec": {"index": 0, "category": "cup", "part": "handle"}, "key": "k", "complete": True, "results": rows,
           "bank_source": "test"}
    write_json(tmp_path / "trials" / "trials" / "trial_00.json", rec)
    s = summarize(tmp_path / "trials")
    assert s["variants"] == ["filter", "no_filter", "look_again", "refine"]
    assert s["successes"]["filter"] == {"50": 0, "100": 1}
    assert s["physics_successes"]["no_filter"] == {"50": 0, "100": 0}
    assert s["physics_failures"]["no_filter"]["100"] == {"object not lifted": 1}
    assert s["physics_failures"]["filter"]["50"] == {"motion planning": 1}           # unplanned: the task's cause
    assert s["plan_status"]["filter"]["50"] == {"planning budget exhausted": 1}
    assert s["look_again"]["look_again"]["50"] == {"triggered": 1, "views": 1, "succeeded_after_views": 1,
                                                   "no_view": 0}
    assert s["look_again"]["look_again"]["100"]["triggered"] == 0                    # reused, not counted again
    assert s["refine"]["refine"]["50"] == {"runs": 1, "planned_refined": 1, "rescued": 1, "physics_rescued": 1}
    assert s["look_again_choose_s"]["n"] == 1 and s["refine_seconds"]["refine"]["n"] == 1
    path = tmp_path / "trials" / "summary.json"
    write_json(path, s)
    make_run(tmp_path / "runs", "pi1")
    write_report([tmp_path / "runs"], tmp_path / "report", log=None, trials=path)
    md = (tmp_path / "report" / "report.md").read_text()
    assert "| paper's pipeline, filter on | 0 [0] | 1 [1] |" in md
    assert "| + look-again views | 1 [1] | 1 [1] |" in md
    assert "| paper, filter on (Sec. IV-B text: three failures of 24 with the filter) | - | 21 |" in md
    assert "| paper's pipeline, filter on | 50 % | motion planning 1 (planning budget exhausted: 1) | " in md
    assert "| + look-again views | 50 % | 1 | 1 | 1 | 0 | - |" in md
    assert "| + grasp refinement | 50 % | 0 | 0 | 0 | 0 | 1 / 1 [1] |" in md
    assert "A view choice took 0.15 s median" in md and "| Grasp refinement (runs that refined) | - | 2.00" in md
