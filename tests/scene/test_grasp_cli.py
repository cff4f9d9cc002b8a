"""``bishtorch grasp`` on a tiny recording written here (80 x 60 px, 6 poses, the tiny bank of
tests/scene/test_scene_cli.py): result.json with a status and the exit code that matches it, the files, the
derived grasp in grasp.mcap; bad input (no /joint_states, an unknown part): exit 2, one line, nothing written."""

import json
from pathlib import Path

import pytest

from bishtorch.cli.main import main
from bishtorch.data.procedural import make_object
from bishtorch.io.recording import read_recording, write_recording
from bishtorch.scene.noise import NoiseCfg
from bishtorch.scene.scan import simulate_scan
from bishtorch.scene.scan_path import make_scan_path
from bishtorch.scene.tabletop import make_scene
from bishtorch.task import CAUSES
from tests.scene.test_scene_cli import CAM, FUSION, PATH_CFG, TINY


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("grasp_cli")


@pytest.fixture(scope="module")
def scan():
    scene = make_scene([make_object("cup", 0, "cup_a"), make_object("hammer", 1, "hammer_b")], seed=0)
    return scene, simulate_scan(scene, make_scan_path(PATH_CFG), CAM, NoiseCfg(), seed=3)


def _write(file: Path, scan, joints: bool = True) -> Path:
    scene, s = scan
    truth = [{"object_id": o.object_id, "name": o.mesh.name, "category": o.category} for o in scene.objects]
    return write_recording(file, s.frames, None, CAM, joint_states=s.q if joints else None,
                           times=(s.times * 1e9).round().long() + 10**9,
                           metadata={"scan_start_ns": str(10**9), "scene_objects": json.dumps(truth)})


def _args(work: Path, *extra: str) -> list[str]:
    return [*TINY, *FUSION, f"data.cache_dir={work / 'cache'}", "progress=false", "task.max_grasps=4", *extra]


def test_grasp_result(work, scan, capsys):
    rec = _write(work / "scan.mcap", scan)
    out = work / "out"
    code = main(["grasp", str(rec), "category=cup", "part=handle", f"out={out}", *_args(work)])
    captured = capsys.readouterr()
    result = json.loads((out / "result.json").read_text())
    # deterministic: on this 6-frame, 80 x 60 scan no cluster is called a cup, so the task fails at classification
    # (exit 1, the cause in one line, the files still written); a planned grasp is tested in tests/task
    assert (result["status"], result["cause"], code) == ("failed", "classification", 1)
    assert result["request"] == {"category": "cup", "part": "handle", "part_index": result["request"]["part_index"]}
    assert result["frames"] == 6 and len(result["clusters"]) >= 1
    assert {"read", "fuse", "clusters", "bank", "bish", "occupancy", "write", "total"} <= set(result["seconds"])
    assert sorted(p.name for p in out.iterdir()) == ["grasp.mcap", "grasp.png", "result.json"]   # nothing staged
    assert (out / "grasp.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    g = result["grasp"]
    derived = read_recording(out / "grasp.mcap").derived
    assert len(derived["parts"]) == len(result["clusters"])
    assert result["cause"] in CAUSES and g["grasp_pose"] is None and "grasp" not in derived
    assert captured.err.count("\n") == 1 and captured.err.startswith(f"bishtorch grasp: {result['cause']}: ")


def _fails(capsys, argv, match: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("bishtorch grasp: ") and match in err, err
    assert err.count("\n") == 1, err


def test_no_joint_states(work, scan, capsys):
    rec = _write(work / "nojoints.mcap", scan, joints=False)
    out = work / "never_joints"
    _fails(capsys, ["grasp", str(rec), "category=cup", "part=handle", f"out={out}", *_args(work)], "/joint_states")
    assert not out.exists()


def test_bad_request(work, scan, capsys):
    rec = _write(work / "scan2.mcap", scan)
    out = work / "never_part"
    _fails(capsys, ["grasp", str(rec), "category=cup", "part=spout", f"out={out}", *_args(work)],
           "has no part 'spout'")
    _fails(capsys, ["grasp", str(rec), "category=cup", f"out={out}", *_args(work)], "part=NAME")
    _fails(capsys, ["grasp", str(rec), "category=teapot", "part=handle", f"out={out}", *_args(work)], "teapot")
    assert not out.exists()
