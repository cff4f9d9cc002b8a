"""Run-folder summaries: the paper's accuracies by hand on a tiny synthetic run, partial runs, staleness."""

import json

import pytest

from bishtorch.eval.summary import RunFormatError, load_run, summarize, write_summary
from bishtorch.provenance import read_json, write_json
from tests.eval import CLOUDS, make_run


def test_summary_numbers(tmp_path):
    s = summarize(make_run(tmp_path))
    assert s["cat_acc"] == pytest.approx(75.0) and s["cat_acc_std"] == pytest.approx(0.0)
    assert s["seg_acc"] == pytest.approx(78.75) and s["seg_acc_std"] == pytest.approx(1.25)
    assert [(r["rep"], r["seed"], r["n_clouds"]) for r in s["per_rep"]] == [(0, 0, 4), (1, 1, 4)]
    assert [r["seg_acc"] for r in s["per_rep"]] == pytest.approx([77.5, 80.0])
    # per-cloud mean instead of pooled points: rep 0 (90 + 70 + 75) / 3, rep 1 (80 + 80 + 80) / 3
    assert [r["seg_acc_object_mean"] for r in s["per_rep"]] == pytest.approx([235 / 3, 80.0])
    assert s["seg_acc_object_mean"] == pytest.approx((235 / 3 + 80) / 2)
    a, b = s["per_category"]["A"], s["per_category"]["B"]
    assert (a["n"], a["n_correct"], a["points"], a["points_correct"]) == (4, 3, 300, 240)
    assert a["cat_acc"] == pytest.approx(75.0) and a["seg_acc"] == pytest.approx(80.0)
    assert b["cat_acc"] == pytest.approx(75.0) and b["seg_acc"] == pytest.approx(100 * 350 / 450)
    assert s["confusion"] == {"categories": ["A", "B"], "matrix": [[3, 1], [1, 3]]}
    t = s["time_per_cloud_s"]
    assert t["median"] == pytest.approx(4.5) and t["stages"] == pytest.approx({"render": 2.25, "segment": 2.25})
    assert s["n_clouds"] == 8 and s["complete"] and s["missing_folds"] == [] and s["failed_folds"] == []
    json.dumps(s, allow_nan=False)  # plain JSON


def test_partial_run(tmp_path):
    folds = {k: v for k, v in CLOUDS.items() if k != (1, 1)}
    run_dir = make_run(tmp_path, folds=folds)
    path = run_dir / "folds" / "r00_f1.json"
    fold = read_json(path)
    write_json(path, {**fold, "clouds": fold["clouds"][:1], "error": "Traceback: boom"})  # crashed after A_2
    s = summarize(run_dir)
    assert not s["complete"] and s["missing_folds"] == ["r01_f1"] and s["failed_folds"] == ["r00_f1"]
    assert (s["folds_done"], s["folds_expected"], s["n_clouds"]) == (2, 4, 5)
    # rep 0: A_1 ok, B_1 wrong, A_2 ok -> 2/3, seg (90 + 70) / 200; rep 1 (fold 0 only): 1/2, seg 40 / 50
    assert [r["cat_acc"] for r in s["per_rep"]] == pytest.approx([200 / 3, 50.0])
    assert s["cat_acc"] == pytest.approx((200 / 3 + 50) / 2) and s["seg_acc"] == pytest.approx(80.0)


def test_no_correct_cloud_gives_null(tmp_path):
    s = summarize(make_run(tmp_path, folds={(0, 0): [("A_1", "A", "B", 10, None)]}))
    assert s["cat_acc"] == 0.0 and s["seg_acc"] is None and s["per_category"]["A"]["seg_acc"] is None
    assert s["confusion"]["matrix"] == [[0, 1], [0, 0]] and len(s["missing_folds"]) == 3


def test_load_run_caches_and_recomputes(tmp_path):
    run_dir = make_run(tmp_path)
    run = load_run(run_dir)
    assert run["summary"]["cat_acc"] == pytest.approx(75.0) and run["method"] == "BiSH-PA"
    assert (run_dir / "summary.json").is_file() and run["run_dir"] == str(run_dir)
    cached = read_json(run_dir / "summary.json")
    write_json(run_dir / "summary.json", {**cached, "cat_acc": -1.0})  # fresh fingerprint: the file is used
    assert load_run(run_dir)["summary"]["cat_acc"] == -1.0
    path = run_dir / "folds" / "r01_f0.json"
    fold = read_json(path)
    fold["clouds"][0]["predicted"] = "A"  # A_1 now right: rep 1 cat 100 %
    fold["clouds"][0]["num_correct"] = 100
    write_json(path, fold)
    assert load_run(run_dir)["summary"]["cat_acc"] == pytest.approx(87.5)
    assert write_summary(run_dir) == run_dir / "summary.json"


def test_malformed_files_name_file_and_field(tmp_path):
    run_dir = make_run(tmp_path)
    run = read_json(run_dir / "run.json")
    del run["method"]
    write_json(run_dir / "run.json", run)
    with pytest.raises(RunFormatError, match=r"run\.json: missing field 'method'"):
        summarize(run_dir)
    run_dir = make_run(tmp_path, name="other")
    path = run_dir / "folds" / "r00_f0.json"
    fold = read_json(path)
    del fold["clouds"][1]["num_points"]
    write_json(path, fold)
    with pytest.raises(RunFormatError, match=r"r00_f0\.json: missing field 'clouds\[1\]\.num_points'"):
        summarize(run_dir)
    run = read_json(run_dir / "run.json")
    run["protocol"]["folds"] = "4"
    write_json(run_dir / "run.json", run)
    with pytest.raises(RunFormatError, match="'protocol.folds' is str"):
        load_run(run_dir)


def test_run_without_folds(tmp_path):
    s = summarize(make_run(tmp_path, folds={}))
    assert s["n_clouds"] == 0 and s["per_rep"] == [] and s["cat_acc"] is None
    assert s["time_per_cloud_s"]["median"] is None
    assert s["missing_folds"] == ["r00_f0", "r00_f1", "r01_f0", "r01_f1"] and not s["complete"]
