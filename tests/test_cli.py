"""The console entry points end to end on tiny settings (CPU, seconds)."""

import json

import pytest

from bishtorch.cli.main import main


def test_help(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in ("demo", "segment-scene", "golden-check", "bench", "train"):
        assert name in out


def test_unknown_command(capsys):
    assert main(["nope"]) == 2
    assert "unknown command 'nope'" in capsys.readouterr().err


def test_demo_tiny(tmp_path, capsys):
    """The held-out object part alone (the scene part: tests/scene/test_scene_cli.py)."""
    out = tmp_path / "demo"
    code = main(["demo", "data.per_category=2", "data.surfels.num_points=600", "render.image_size=96",
                 f"data.cache_dir={tmp_path / 'cache'}", f"out_dir={out}", "scene.enabled=false"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert "scene" not in summary and not (out / "scan.mcap").exists()
    assert summary["holdout"] == "cup_0000" and summary["bank_objects"] == 7
    # seeded and deterministic: the held-out cup is called a cup against 7 bank objects, and most points are right
    assert summary["predicted_category"] == "cup" and summary["category_correct"] is True
    assert 0.7 <= summary["point_accuracy"] <= 1.0
    for name in ("silhouettes.png", "labels.png", "segmentation.png", "cloud.ply", "cloud_predicted.ply"):
        assert (out / name).stat().st_size > 0
    assert "point accuracy" in capsys.readouterr().out


def test_demo_bad_override(tmp_path, capsys):
    assert main(["demo", "holdout=nothing_like_it", "data.per_category=1", "data.surfels.num_points=300",
                 "render.image_size=64", f"data.cache_dir={tmp_path}", f"out_dir={tmp_path / 'o'}"]) == 2
    assert "holdout: no object named 'nothing_like_it'" in capsys.readouterr().err
    assert main(["demo", "scene.camera_scale=0.001", f"out_dir={tmp_path / 'o'}"]) == 2
    assert "scene.camera_scale=0.001 leaves a 1 x 0 px camera" in capsys.readouterr().err
    assert main(["demo", "scene.nothing=1", f"out_dir={tmp_path / 'o'}"]) == 2
    assert "scene.nothing" in capsys.readouterr().err


@pytest.mark.parametrize("args", [["golden-check", "--help"], ["bench", "--help"]])
def test_subcommand_help(args):
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 0
