"""The comparison report on synthetic runs: files, rows of results.json, Markdown tables beside the paper."""

import json

import pytest

from bishtorch.cli.main import main
from bishtorch.eval.report import DEFAULT_PAPER, EXAMPLES_NOTE, fmt_time
from bishtorch.provenance import read_json, write_json
from tests.eval import CLOUDS, make_completeness_run, make_run

PI2 = {"name": "Pi2", "image_size": 512, "k_data": 5, "k_test": 10, "num_views": 40}


@pytest.fixture
def runs(tmp_path):
    root = tmp_path / "runs"
    make_run(root / "paper_table2", "pi1", examples=True)
    make_run(root / "paper_table2", "pi2", params=PI2, folds={k: v for k, v in CLOUDS.items() if k != (1, 1)})
    make_run(root / "paper_table3", "bish_psb", table="III")
    make_run(root / "paper_table3", "pointnet_psb", table="III", method="PointNet", params={})
    make_run(root / "other", "procedural", source="procedural")
    return root


def test_report_files_and_tables(runs, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["report", str(runs), "--out", str(out), "--title", "Test report"]) == 0
    printed = capsys.readouterr().out
    for name in ("report.md", "report.html", "results.json", "figures/time_per_cloud.png"):
        assert (out / name).stat().st_size > 0 and f"{name}" in printed
    assert len(list((out / "figures").glob("per_category_*.png"))) == 5
    assert len(list((out / "figures").glob("confusion_*.png"))) == 4          # all but Pi2
    assert len(list((out / "figures" / "examples").rglob("*.png"))) == 2       # A and B of the pi1 run
    assert printed.count("wrote ") == len([p for p in out.rglob("*") if p.is_file()])

    results = read_json(out / "results.json")
    rows = {(r["table"], r["dataset"], r["method"], json.dumps(r["params"])): r for r in results}
    assert len(rows) == 5
    pi1 = rows[("II", "psb2", "BiSH-PA", '"Pi1"')]
    assert pi1["cat_acc"] == pytest.approx(75.0) and pi1["seg_acc"] == pytest.approx(78.75)
    assert pi1["time_per_cloud_s"] == pytest.approx(4.5) and pi1["device"] == "cpu (test)"
    assert pi1["runs"][0].endswith("paper_table2/pi1") and pi1["complete"] and pi1["mode"] == "fidelity"
    assert pi1["paper"] == {"cat_acc": 71.42, "seg_acc": 90.38, "time_s": 10}
    assert not rows[("II", "psb2", "BiSH-PA", '"Pi2"')]["complete"]
    assert rows[("III", "psb2", "PointNet", "{}")]["paper"]["cat_acc"] == 72.33
    assert rows[("II", "procedural2", "BiSH-PA", '"Pi1"')]["paper"] is None

    md = (out / "report.md").read_text()
    assert md.startswith("# Test report")
    variant = "BiSH-PA · psb2 · fidelity · knn · released · as distributed"
    assert (f"| Pi1 | 256 | 5/10 | 40 | {variant} | 75.00 | 71.42 | +3.58 | 78.75 ± 1.25 | 90.38 | -11.63 "
            f"| 4.50 | 10 | complete |") in md
    # Pi2 lacks r01_f1: rep 0 cat 75 %, rep 1 (fold 0: A_1 wrong, B_1 right) 50 % -> 62.50 ± 12.50
    assert f"| Pi2 | 512 | 5/10 | 40 | {variant} | 62.50 ± 12.50 | 70.00 | -7.50 |" in md
    assert "| partial: 3/4 folds |" in md
    assert f"| Pi3 | 256 | 10/20 | 40 | {variant} | not run | 71.75 |" in md
    other = "BiSH-PA · procedural2 · fidelity · knn · released · as distributed"
    assert f"| Pi1 | 256 | 5/10 | 40 | {other} | 75.00 | – | – | 78.75 ± 1.25 | – | – | 4.50 | – | complete |" in md
    assert "| Pi4 | 256 | 5/10 | 24 | BiSH-PA · procedural2" not in md  # no paper rows for a dataset it lacks
    assert "|  | BiSH-PA | PointNet | PointNet-TL |" in md
    assert "| Cat. (%) ours | 75.00 | 75.00 | not run |" in md
    assert "| Cat. (%) paper | 71.42 | 72.33 | 85.31 |" in md
    assert "| Δ Segm. | -11.63 | -0.27 | – |" in md
    assert "| repetitions x folds | 2 x 2 | 2 x 2 | – |" in md
    assert "Intel i7-6700 @ 3.40GHz" in md and "GeForce GTX 980 Ti" in md and "cpu (test)" in md
    assert "`abc123`" in md and EXAMPLES_NOTE in md
    assert "ours 4 objects, 2 categories, clouds: synthetic; paper 285 objects, 15 categories" in md
    assert ("protocol, Table III: ours 2 repetition(s) x 2 folds; paper 10 repetition(s) x 4 folds "
            "(BiSH-PA Pi1 (psb2 · fidelity · knn · released · as distributed); PointNet (psb2 ·") in md
    assert "protocol, Table II: ours 2 repetition(s) x 2 folds; paper 4 folds, repetitions not stated" in md
    assert "Table II, BiSH-PA Pi2 (psb2 · fidelity · knn · released · as distributed): partial: 3/4 folds" in md

    # the first screen: the headline table and picture before the folded run settings, then Table II
    head = md.split("## At a glance", 1)[1].split("<details>", 1)[0]
    assert "| Table II, psb2, BiSH-PA Pi1 (fidelity) | 75.00 | 71.42 | 78.75 | 90.38 | 2 x 2 | complete |" in head
    assert "| Table III, psb2, PointNet | 75.00 | 72.33 |" in head and "figures/headline.png" in head
    assert "procedural2" not in head and "Pi2" not in head        # no counterpart in the paper; not Pi1
    assert md.index("<details><summary>Run settings") < md.index("## What was run") < md.index("</details>") \
        < md.index("## Table II")

    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 5 + 4 + 1 + 1  # + headline; examples are linked, not embedded
    assert "<details><summary>Run settings" in page
    assert 'src="figures/examples/' in page and "<td>Pi1</td>" in page and "<code>bishtorch report</code>" in page


def test_report_glob_and_rerun(runs, tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["report", str(runs / "paper_table3" / "*"), "--out", str(out), "--examples-per-category", "0"]) == 0
    rows = read_json(out / "results.json")
    assert sorted(r["method"] for r in rows) == ["BiSH-PA", "PointNet"] and {r["table"] for r in rows} == {"III"}
    assert "No Table II run." in (out / "report.md").read_text()
    stale = out / "figures" / "per_category_old.png"
    stale.write_bytes(b"x")
    assert main(["report", str(runs / "paper_table3" / "bish_psb"), "--out", str(out)]) == 0
    assert not stale.exists() and len(read_json(out / "results.json")) == 1


def test_report_errors(runs, tmp_path, capsys):
    assert main(["report", str(tmp_path / "nothing_here"), "--out", str(tmp_path / "o")]) == 2
    assert "no run folder (no run.json) found" in capsys.readouterr().err
    path = runs / "paper_table3" / "bish_psb" / "run.json"
    run = read_json(path)
    del run["dataset"]["name"]
    write_json(path, run)
    assert main(["report", str(runs), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "'dataset.name'" in err
    path.write_text("{not json")
    assert main(["report", str(runs), "--out", str(tmp_path / "o")]) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_fmt_time():
    assert [fmt_time(t) for t in (0.01234, 0.4, 1.234, 12.34, 123.4, 10, None)] == [
        "0.0123", "0.400", "1.23", "12.3", "123", "10", "–"]


def test_report_of_a_run_without_folds(tmp_path, capsys):
    make_run(tmp_path / "runs", "started", folds={})
    out = tmp_path / "o"
    assert main(["report", str(tmp_path / "runs"), "--out", str(out)]) == 0
    (row,) = read_json(out / "results.json")
    assert row["cat_acc"] is None and row["n_clouds"] == 0 and not row["complete"]
    md = (out / "report.md").read_text()
    assert "| Pi1 | 256 | 5/10 | 40 |" in md and "| – | 71.42 | – | – | 90.38 | – | – | 10 | partial: 0/4 folds |" in md


def _completeness_runs(root):
    for f in (0.25, 0.5, 0.75, 1.0):
        for flt in (False, True):
            make_completeness_run(root / "rd_completeness", f, flt)
    make_run(root / "rd_table3", "bish_rd", table="III", source="rd_sim")


def test_report_rd_sim_table3_and_completeness(tmp_path, capsys):
    _completeness_runs(tmp_path / "runs")
    out = tmp_path / "report"
    assert main(["report", str(tmp_path / "runs"), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    # Table III: the rd_sim block beside the paper's RD rows, labelled as simulated
    assert "### rd_sim2: simulated RD-like (not the paper's real scans); paper: RD (real scans)" in md
    assert "| Cat. (%) ours | 75.00 | not run | not run |" in md
    assert "| Cat. (%) paper | 100.00 | 61.00 | 40.00 |" in md and "| Segm. (%) paper | 93.12 | 48.69 | 39.95 |" in md
    assert "dataset rd_sim2 vs the paper's RD: ours simulated RD-like (not the paper's real scans), 4 objects" in md
    # the completeness section: one line per level and filter setting, numbers from the fold files
    assert "## Segmentation accuracy vs scan completeness" in md
    assert "| 25 % | off | 100.00 | 60.00 | 40.0 / 40 | 1 | 0 |" in md
    assert "| 25 % | on | 100.00 | 64.00 | 16.0 / 40 | 1 | 2 |" in md  # B_2: 40 views, in both repetitions
    assert "| 100 % | on | 100.00 | 94.00 | 8.0 / 40 | 0 | 0 |" in md
    assert md.index("| 25 % | off |") < md.index("| 100 % | off |") < md.index("| 25 % | on |")
    assert "holds no numbers for it, so no paper values are shown" in md
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figs.count("completeness_bish-pa-pi1-rd-sim2-fidelity-knn-released-as-distributed.png") == 1
    assert len([f for f in figs if f.startswith("per_category_")]) == 1        # the Table III row only
    assert len([f for f in figs if f.startswith("confusion_")]) == 1
    rows = read_json(out / "results.json")
    comp = [r for r in rows if r["table"] == "completeness"]
    assert len(comp) == 8 and all(r["simulated"] == "simulated RD-like (not the paper's real scans)" for r in rows)
    r25 = next(r for r in comp if r["scan"] == {"test_fraction": 0.25, "view_filter": True})
    assert r25["seg_acc"] == pytest.approx(64.0) and r25["completeness"]["not_observed"] == 1
    assert r25["completeness"]["filter_fallbacks"] == 2 and r25["paper"] is None
    (t3,) = [r for r in rows if r["table"] == "III"]
    assert t3["paper"] == {"cat_acc": 100.0, "seg_acc": 93.12} and "scan" not in t3


def test_report_completeness_beside_paper_fig11_when_given(tmp_path, capsys):
    _completeness_runs(tmp_path / "runs")
    paper = read_json(DEFAULT_PAPER)
    paper["fig_11"] = {"title": "test figure", "source": "Fig. 11 (test)", "measure": "successes",
                       "rows": [{"completeness": f, "view_filter": flt, "value": 10 * f + flt}
                                for f in (0.25, 1.0) for flt in (False, True)]}
    write_json(tmp_path / "paper.json", paper)
    out = tmp_path / "report"
    assert main(["report", str(tmp_path / "runs"), "--out", str(out), "--paper", str(tmp_path / "paper.json")]) == 0
    md = (out / "report.md").read_text()
    assert "so no paper values are shown" not in md
    assert "Paper, Fig. 11 (test): test figure (successes)" in md and "| 25 % | on | 3.5 |" in md
    assert "; right: the paper's Fig. 11 (test)" in md


def test_report_carries_rows_of_an_earlier_report(runs, tmp_path, capsys):
    first = tmp_path / "first"
    assert main(["report", str(runs), "--out", str(first), "--examples-per-category", "0"]) == 0
    earlier = read_json(first / "results.json")
    # the runs of Table II are gone; Table III's PointNet column is replaced by a run with another recipe
    pointnet = make_run(tmp_path / "new", "pointnet_new", table="III", method="PointNet",
                        params={"name": "200 epochs"}, folds={k: v for k, v in CLOUDS.items() if k[0] == 0})
    (pointnet / "curves.png").write_bytes((first / "figures" / "headline.png").read_bytes())
    out = tmp_path / "second"
    assert main(["report", str(pointnet), "--carry", str(first / "results.json"), "--out", str(out)]) == 0
    rows = read_json(out / "results.json")
    carried = [r for r in rows if r.get("carried_from")]
    assert len(rows) == 5 and len(carried) == 4                            # the old PointNet row left
    assert {r["params"] if isinstance(r["params"], str) else r["params"]["name"] for r in rows
            if r["method"] == "PointNet"} == {"200 epochs"}
    for old in carried:                                                    # recorded numbers, unchanged
        (same,) = [e for e in earlier if e["runs"] == old["runs"]]
        assert {k: old[k] for k in same} == same
    md = (out / "report.md").read_text()
    assert "| Pi1 | 256 | 5/10 | 40 | BiSH-PA · psb2 · fidelity · knn · released · as distributed | 75.00 |" in md
    assert "| complete (carried) |" in md and "carried row(s)" in md and "`abc123`" in md
    assert "| repetitions x folds | 2 x 2 | 1 x 2 | – |" in md             # folds recorded by the first report
    assert "figures/curves_pointnet-new.png" in md and (out / "figures" / "curves_pointnet-new.png").is_file()
    assert not list((out / "figures").glob("per_category_*psb2-bish-pa-pi2*"))  # carried: no per-run detail
    # carrying the output's own results.json works (read before it is rewritten), and bad files are named
    drawn = sorted(p.name for p in (out / "figures").glob("per_category_*.png"))
    assert drawn == ["per_category_tiii-psb2-pointnet-200-epochs-fidelity-knn-released-as-distributed.png"]
    assert main(["report", "--carry", str(out / "results.json"), "--out", str(out)]) == 0
    assert len(read_json(out / "results.json")) == 5
    assert sorted(p.name for p in (out / "figures").glob("per_category_*.png")) == drawn   # kept, as drawn
    assert "per category (carried: drawn by the earlier report)" in (out / "report.md").read_text()
    bad = tmp_path / "bad.json"
    write_json(bad, [{"table": "II"}])
    assert main(["report", "--carry", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.json: row 0: missing field(s) dataset" in err and not (tmp_path / "o").exists()
    with pytest.raises(SystemExit):
        main(["report", "--out", str(tmp_path / "o")])                    # neither runs nor --carry


def test_report_selection_section(runs, tmp_path, capsys):
    sel = tmp_path / "selection"
    rows = [{"mode": "fidelity", "categorize": "K=2", "segment": "top1-knn", "cat_acc": 66.0, "seg_acc": 88.9104,
             "time_s_median": 0.4263, "time_derived": False},
            {"mode": "clean", "categorize": "K=8", "segment": "top1-knn", "cat_acc": 81.0, "seg_acc": 89.58,
             "time_s_median": 0.71, "time_derived": True}]
    write_json(sel / "ablation.json", {"fold_seed": 100, "clouds": 300, "rows": rows})
    write_json(sel / "selection.json", {"steps": ["1. clean", "2. eq4"]})
    first = tmp_path / "first"
    assert main(["report", str(runs), "--out", str(first), "--examples-per-category", "0"]) == 0
    (sel / "yaw_psb15.png").write_bytes((first / "figures" / "headline.png").read_bytes())
    out = tmp_path / "r"
    assert main(["report", str(runs), "--selection", str(sel), "--out", str(out), "--examples-per-category", "0"]) == 0
    md = (out / "report.md").read_text()
    assert "## Beyond the paper: the selection protocol" in md and "fold seed 100 (300 test clouds" in md
    assert "| fidelity | K=2 | top1-knn | 66.00 | 88.91 | 0.426 |" in md and "| 81.00 | 89.58 | 0.710* |" in md
    assert "Selection, by the rule written before the results (`README.md` there): 1. clean; 2. eq4." in md
    assert (out / "figures" / "selection_yaw_psb15.png").is_file()


def test_report_fidelity_gap_section(runs, tmp_path, capsys):
    gap = {"paper": {"cat_acc": 71.42, "seg_acc": 90.38},
           "h1_categories": {"ours": {"clouds": 300, "cat_acc": 69.0, "seg_acc": 86.29},
                             "swaps": {"-Bird +Mech": {"clouds": 300, "cat_acc": 72.67, "seg_acc": 87.10},
                                       "-Armadillo +Mech": {"clouds": 300, "cat_acc": 70.33, "seg_acc": 89.52}},
                             "every_15_of_19": {"subsets": 3876, "cat_min": 56.0, "cat_median": 64.67,
                                                "cat_max": 72.67, "seg_min": 76.84, "seg_median": 82.98,
                                                "seg_max": 90.62, "below_ours_cat": 3689, "below_ours_seg": 3547,
                                                "reach_paper_cat": 6, "reach_paper_seg": 1, "reach_paper_both": 0}},
           "runs": {"radius0.75": {"overrides": ["data.surfels.radius_m=0.0075"], "clouds": 300, "cat_acc": 66.33,
                                   "seg_acc": 87.70},
                    "psb19": {"overrides": ["data=psb"], "clouds": 380, "cat_acc": 1.0, "seg_acc": 2.0},
                    "near0.25": {"overrides": ["render.near=0.25"], "clouds": 300, "cat_acc": 72.0, "seg_acc": 91.0}},
           "h2_subsets_exact_new_folds": {"runs": {"sub19-s1": {"clouds": 285, "cat_acc": 63.86, "seg_acc": 86.29}}}}
    path = tmp_path / "gap.json"
    write_json(path, gap)
    out = tmp_path / "r"
    assert main(["report", str(runs), "--fidelity-gap", str(path), "--out", str(out),
                 "--examples-per-category", "0"]) == 0
    md = (out / "report.md").read_text()
    assert "## The fidelity gap: hypotheses tested" in md
    assert "| baseline | our 15 categories (300 models), fold seed 0 | 300 | 69.00 | 86.29 | +0.00 | +0.00 | no |" in md
    assert "| which categories | best single swap for Cat.: -Bird +Mech | 300 | 72.67 | 87.10 | +3.67 | +0.81 | no |" \
        in md
    assert "best single swap for Segm.: -Armadillo +Mech | 300 | 70.33 | 89.52 | +1.33 | +3.23 | no |" in md
    assert "| which models | 19 per category, new 4-fold split (sub19-s1) | 285 | 63.86 |" in md
    assert "| surfel radius | radius0.75: data.surfels.radius_m=0.0075 | 300 | 66.33 | 87.70 | -2.67 | +1.41 | no |" \
        in md
    assert "| near plane | near0.25: render.near=0.25 | 300 | 72.00 | 91.00 | +3.00 | +4.71 | yes |" in md
    assert "psb19" not in md.split("## The fidelity gap")[1]        # the baseline run is the baseline row
    assert "reaching the paper: 6 in Cat., 1 in Segm., 0 in both" in md
    del gap["h1_categories"]["ours"]["seg_acc"]
    write_json(path, gap)
    bad = tmp_path / "bad"
    assert main(["report", str(runs), "--fidelity-gap", str(path), "--out", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "gap.json: missing field h1_categories.ours.seg_acc" in err and not bad.exists()


def _one_rep(correct_a2: int) -> dict:
    """One repetition, 2 folds: cat 100 %, seg (90 + correct_a2 + 150 + 40) / 400."""
    return {(0, 0): [("A_1", "A", "A", 100, 90), ("B_1", "B", "B", 50, 40)],
            (0, 1): [("A_2", "A", "A", 100, correct_a2), ("B_2", "B", "B", 150, 150)]}


def test_report_named_mode_and_yaw_curve(tmp_path):
    """A named mode beyond the paper (``beyond_paper`` in run.json) gets its own variant, a headline row and its
    Table III column; runs of the yaw protocol get the pose-robustness section: one row per yaw, the spread and
    whether it is flat within 2 points."""
    root = tmp_path / "runs"
    make_run(root, "paper", table="III")
    named = {"beyond_paper": {"yaw_search_deg": [0.0, 9.0, 18.0]}, "mode": "clean", "categorize": "eq4"}
    make_run(root, "named", table="III", examples=True, **named)
    for yaw, k in ((0.0, 100), (20.0, 95), (40.0, 99)):
        make_run(root, f"yaw{yaw:g}", table="yaw", folds=_one_rep(k), **named,
                 protocol={"folds": 2, "repetitions": 1, "seeds": [0], "yaw_deg": yaw})
    out = tmp_path / "r"
    assert main(["report", str(root), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    head = md.split("## At a glance")[1].split("\n## ")[0]
    worst = md.split("## Named mode: worst and best clouds")[1].split("\n## ")[0]
    assert "First repetition: 4 test clouds, 1 of them put in another category" in worst   # B_1
    # rep 0, categorized right: A_2 70 %, B_2 75 %, A_1 90 % -> one worst, one best
    assert "| worst | A_2 | A | A | 70.00 | – |" in worst and "| best | A_1 | A | A | 90.00 | below |" in worst
    assert "B_1" not in worst and "B_2" not in worst
    ex_dir = out / "figures" / "examples" / next((out / "figures" / "examples").glob("*clean*")).name
    assert (ex_dir / "best.png").is_file() and not (ex_dir / "worst.png").exists()     # A_2's labels not saved
    assert "| Table III, psb2, BiSH-PA (fidelity) | 75.00 |" in head
    assert ("| Table III, psb2, BiSH-PA (named mode: clean, eq4, yaw search 0-18 deg (3 turns)) | 75.00 | 71.42 |"
            in head)
    assert "yaw" not in head.replace("yaw search", "")                    # the yaw rows are not headline rows
    assert "| BiSH-PA (clean · knn · eq4 · as distributed · yaw search 0-18 deg (3 turns)) |" in md   # Table III
    assert head.index("(fidelity)") < head.index("(named mode")
    yaw = md.split("## Pose robustness: accuracy against yaw")[1].split("\n## ")[0]
    # seg: (90 + k + 150 + 40) / 400 -> 95.00, 93.75, 94.75
    assert "| 0 | 100.00 | 95.00 | 4 |" in yaw and "| 20 | 100.00 | 93.75 | 4 |" in yaw
    assert "| 40 | 100.00 | 94.75 | 4 |" in yaw and yaw.index("| 0 |") < yaw.index("| 20 |") < yaw.index("| 40 |")
    assert "Spread over the yaws run (0, 20, 40 deg): Cat. 0.00, Segm. 1.25 points: flat within 2 points." in yaw
    assert (out / "figures" / "yaw_curves.png").is_file()
    assert not list((out / "figures").glob("*yaw0*"))                    # no per-category / confusion per yaw
    rows = read_json(out / "results.json")
    yaws = sorted(r["yaw_deg"] for r in rows if r["table"] == "yaw")
    assert yaws == [0.0, 20.0, 40.0]
    assert {r["beyond"] for r in rows if r["table"] == "III"} == {None, "yaw search 0-18 deg (3 turns)"}
    # carried again: the yaw rows and the named mode keep their keys (no duplicate, nothing lost)
    again = tmp_path / "again"
    assert main(["report", "--carry", str(out / "results.json"), "--out", str(again),
                 "--examples-per-category", "0"]) == 0
    assert len(read_json(again / "results.json")) == len(rows)
    assert "Spread over the yaws run (0, 20, 40 deg)" in (again / "report.md").read_text()
