"""End to end on a tiny configuration: `bishtorch evaluate` (one run and a two-job sweep), resume, then
`bishtorch report` on the outputs."""

import json

from bishtorch.cli import evaluate, report

TINY = ["data=procedural", "data.categories=[cup,hammer]", "data.per_category=4", "data.surfels.num_points=500",
        "views=fibonacci24", "views.num_views=6", "render.image_size=48", "protocol.folds=2",
        "protocol.examples_per_category=1", "progress=false"]


def test_evaluate_resume_and_report(tmp_path, capsys):
    out = tmp_path / "runs"
    assert evaluate.main([*TINY, f"out_root={out}", "name=tiny"]) == 0
    run_dir = out / "evaluate" / "tiny"
    run = json.loads((run_dir / "run.json").read_text())
    assert run["status"] == "complete" and run["method"] == "BiSH-PA"
    assert run["params"]["image_size"] == 48 and run["params"]["num_views"] == 6
    assert run["meta"]["commit"] and run["config"]["protocol"]["folds"] == 2
    summary = json.loads((run_dir / "summary.json").read_text())
    folds = [json.loads((run_dir / "folds" / f"r00_f{k}.json").read_text()) for k in range(2)]
    clouds = [c for f in folds for c in f["clouds"]]
    assert len(clouds) == 8 and summary["n_clouds"] == 8
    right = [c for c in clouds if c["predicted"] == c["category"]]
    assert summary["cat_acc"] == 100.0 * len(right) / 8
    if right:
        want = 100.0 * sum(c["num_correct"] for c in right) / sum(c["num_points"] for c in right)
        assert abs(summary["seg_acc"] - want) < 1e-9
    assert "categorization" in capsys.readouterr().out

    # the same command again resumes: nothing is recomputed, the fold files stay as they were
    before = {p.name: p.read_text() for p in (run_dir / "folds").iterdir()}
    assert evaluate.main([*TINY, f"out_root={out}", "name=tiny"]) == 0
    assert {p.name: p.read_text() for p in (run_dir / "folds").iterdir()} == before
    # other settings into the same folder: an error naming the folder, not a mixed run
    assert evaluate.main([*TINY, f"out_root={out}", "name=tiny", "bish.k_test=6"]) == 2
    assert "other settings" in capsys.readouterr().err

    # a sweep: one folder per parameter set
    assert evaluate.main(["-m", *TINY, f"out_root={out}", "experiment_name=sweep", "bish.fusion=knn,graphcut"]) == 0
    swept = sorted(p.name for p in (out / "sweep").iterdir() if (p / "run.json").is_file())
    assert swept == ["procedural-pi1-fidelity-graphcut-released-as_distributed",
                     "procedural-pi1-fidelity-knn-released-as_distributed"]

    rep = tmp_path / "report"
    assert report.main([str(out), "--out", str(rep)]) == 0
    rows = json.loads((rep / "results.json").read_text())
    assert len(rows) >= 1 and all(0.0 <= r["cat_acc"] <= 100.0 for r in rows)
    md = (rep / "report.md").read_text()
    assert "Table II" in md and (rep / "report.html").is_file()
    assert any(p.suffix == ".png" for p in (rep / "figures").rglob("*"))


def test_evaluate_on_rd_sim_with_the_completeness_options(tmp_path, capsys):
    from tests.eval import tiny_rd

    rd = tiny_rd(tmp_path / "rd_sim")
    out = tmp_path / "runs"
    small = ["data=rd_sim", f"data.rd_root={rd}", "views=fibonacci24", "views.num_views=8", "render.image_size=48",
             "bank.k_proto=1", "protocol.folds=2", "protocol.examples_per_category=0", "progress=false",
             f"out_root={out}"]
    assert evaluate.main([*small, "name=plain"]) == 0
    plain = json.loads((out / "evaluate" / "plain" / "run.json").read_text())
    assert plain["status"] == "complete" and plain["dataset"]["source"] == "rd_sim"
    assert plain["dataset"]["num_objects"] == 4 and plain["protocol"] == {"folds": 2, "repetitions": 1, "seeds": [0]}
    assert "simulated RD-like scans (not the paper's real scans)" in plain["dataset"]["clouds"]
    assert any("simulated RD-like dataset (2 cup, 2 hammer)" in n for n in plain["notes"])
    assert "completeness" not in json.loads((out / "evaluate" / "plain" / "summary.json").read_text())

    assert evaluate.main([*small, "name=half", "+protocol.test_fraction=0.5", "+protocol.view_filter=true"]) == 0
    run = json.loads((out / "evaluate" / "half" / "run.json").read_text())
    assert run["protocol"]["test_fraction"] == 0.5 and run["protocol"]["view_filter"] is True
    assert run["protocol"]["bank_fraction"] == 1.0
    assert any("test clouds at 0.5, viewpoint-aware filter on" in n for n in run["notes"])
    summary = json.loads((out / "evaluate" / "half" / "summary.json").read_text())
    comp = summary["completeness"]
    assert comp["test_fraction"] == 0.5 and comp["view_filter"] is True and comp["not_observed"] == 0
    assert 1 <= comp["views_used_mean"] <= comp["views_kept_mean"] < 8 and summary["n_clouds"] == 4
    assert "filter" in summary["time_per_cloud_s"]["stages"]
    capsys.readouterr()
    assert evaluate.main([*small, "name=bad", "+protocol.test_fraction=1.5"]) == 2
    assert "test_fraction" in capsys.readouterr().err


def test_evaluate_with_turned_test_clouds_and_the_yaw_search(tmp_path, capsys):
    """``+protocol.yaw_deg`` turns the test clouds, ``+bish.yaw_search_deg`` / ``+bish.top_k`` are the segmenter's
    options beyond the paper; run.json records them (``beyond_paper``), the fold records the yaw and kept turn."""
    out = tmp_path / "runs"
    args = [*TINY, f"out_root={out}", "name=yaw", "+protocol.yaw_deg=20", "+bish.yaw_search_deg=[0,-20]",
            "+bish.top_k=2", "bish.categorize=eq4"]
    assert evaluate.main(args) == 0
    run_dir = out / "evaluate" / "yaw"
    run = json.loads((run_dir / "run.json").read_text())
    assert run["protocol"]["yaw_deg"] == 20.0 and run["categorize"] == "eq4"
    assert run["beyond_paper"] == {"top_k": 2, "yaw_search_deg": [0.0, -20.0]}
    clouds = [c for k in range(2) for c in json.loads((run_dir / "folds" / f"r00_f{k}.json").read_text())["clouds"]]
    assert len(clouds) == 8 and all(c["yaw_deg"] == 20.0 and c["turn_deg"] in (0.0, -20.0) for c in clouds)
    assert evaluate.main([*TINY, f"out_root={out}", "name=bad", "+protocol.yaw_deg=400"]) == 2
    assert "yaw_deg" in capsys.readouterr().err
