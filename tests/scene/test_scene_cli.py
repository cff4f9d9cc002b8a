"""``bishtorch segment-scene`` on a tiny recording written here (80 x 60 px, 6 poses): result.json, the derived
data, the bank cache, the errors (exit 2, one line, nothing written); the demo's scene part and its reproduction
from the recording; the sub-bank of the demo equals a bank built without the held-out object."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from bishtorch.cli.main import main
from bishtorch.data.procedural import make_object
from bishtorch.io.recording import read_recording, write_recording
from bishtorch.scene.noise import NoiseCfg
from bishtorch.scene.scan import simulate_scan
from bishtorch.scene.scan_path import ScanPathCfg, make_scan_path
from bishtorch.scene.tabletop import make_scene
from bishtorch.sensor.camera import CameraCfg

CAM = CameraCfg.from_fov(80, 60, CameraCfg().fov_x_deg, min_range=0.4, max_range=2.0)
PATH_CFG = ScanPathCfg(poses_per_arc=3, ik_starts=2, ik_iters=60)
TINY = ["data.per_category=2", "data.surfels.num_points=600", "render.image_size=32", "bank.k_proto=1"]
FUSION = ["pipeline.fusion.voxel_size=0.01"]


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("scene_cli")


@pytest.fixture(scope="module")
def path():
    return make_scan_path(PATH_CFG)


def _record(file: Path, objects, path, seed: int = 3) -> Path:
    scene = make_scene(objects, seed=0)
    scan = simulate_scan(scene, path, CAM, NoiseCfg(), seed=seed)
    truth = [{"object_id": o.object_id, "name": o.mesh.name, "category": o.category} for o in scene.objects]
    return write_recording(file, scan.frames, None, CAM, joint_states=scan.q,
                           times=(scan.times * 1e9).round().long() + 10**9,
                           metadata={"scan_start_ns": str(10**9), "scene_objects": json.dumps(truth)})


@pytest.fixture(scope="module")
def recording(work, path) -> Path:
    return _record(work / "scan.mcap", [make_object("cup", 0, "cup_a"), make_object("hammer", 1, "hammer_b")], path)


def _args(work: Path, *extra: str) -> list[str]:
    return [*TINY, *FUSION, f"data.cache_dir={work / 'cache'}", "progress=false", *extra]


@pytest.fixture(scope="module")
def result(work, recording) -> dict:
    out = work / "out"
    assert main(["segment-scene", str(recording), f"out={out}", *_args(work)]) == 0
    return json.loads((out / "result.json").read_text())


def test_result_json(result, work, recording):
    out = work / "out"
    assert result["recording"] == str(recording) and result["frames"] == 6 and result["ground_truth"]
    assert result["camera"]["width"] == 80 and result["map_points"] > 0 and result["category"] is None
    bank = result["bank"]
    assert bank["objects"] == 8 and not bank["loaded"] and Path(bank["path"]).is_file()
    assert Path(bank["path"]).parent == work / "cache" / "banks"
    assert {"read", "fuse", "clusters", "bank", "bish", "write", "total"} <= set(result["seconds"])
    clusters = result["clusters"]
    assert len(clusters) >= 2 and [c["index"] for c in clusters] == list(range(len(clusters)))
    assert [c["points"] for c in clusters] == sorted((c["points"] for c in clusters), reverse=True)
    assert sum(c["points"] for c in clusters) <= result["map_points"]
    for c in clusters:
        assert c["category"] in bank["categories"] and set(c["scores"]) == set(bank["categories"])
        assert c["category"] == min(c["scores"], key=c["scores"].get)
        assert 0.0 <= c["confidence"] <= 1.0
        assert c["views_kept"] == len(c["views"]) and 0 < c["views_kept"] <= 40
        assert sum(c["part_points"].values()) == c["points"]
        assert set(c["seconds"]) == {"filter", "render", "categorize", "segment"}
    # Both objects are found, with their ground truth from the recording's metadata.
    truth = {c["truth"]["name"] for c in clusters if "truth" in c}
    assert truth == {"cup_a", "hammer_b"}
    for c in clusters:
        if c.get("truth", {}).get("category_correct"):
            assert 0.0 <= c["truth"]["point_accuracy"] <= 1.0
    assert sorted(Path(f).name for f in result["files"]) == ["result.json", "scene.png", "segmented.mcap",
                                                             "segmented.ply"]
    assert sorted(p.name for p in out.iterdir()) == ["result.json", "scene.png", "segmented.mcap", "segmented.ply"]
    assert (out / "scene.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_segmented_recording_and_ply(result, work, recording):
    import hashlib

    from bishtorch.io.clouds import read_point_cloud

    out = work / "out"
    src, seg = read_recording(recording), read_recording(out / "segmented.mcap")
    assert torch.equal(seg.frames.depth, src.frames.depth) and torch.equal(seg.poses, src.poses)
    assert seg.metadata["bishtorch"]["segmented_by"] == "bishtorch segment-scene"
    d = seg.derived
    assert len(d["fused"]) == result["map_points"] and d["clusters"]["cluster_of"].shape == (result["map_points"],)
    assert len(d["parts"]) == len(result["clusters"])
    for part, c in zip(d["parts"], result["clusters"], strict=True):
        assert (part.name, part.category, len(part)) == (c["name"], c["category"], c["points"])
        assert int((d["clusters"]["cluster_of"] == c["index"]).sum()) == c["points"]
        assert hashlib.sha256(part.labels.numpy().tobytes()).hexdigest()[:16] == c["labels_sha256"]
    pts, colors, _ = read_point_cloud(out / "segmented.ply")
    assert pts.shape == (result["map_points"], 3) and colors is not None
    torch.testing.assert_close(torch.from_numpy(pts).float(), d["fused"].points)
    # Cluster points in the colour of their predicted part, the others grey.
    from bishtorch import viz
    from bishtorch.task.pictures import GREY

    want = np.tile(GREY, (len(pts), 1))
    for part, c in zip(d["parts"], result["clusters"], strict=True):
        assert bool((part.labels >= 0).all())
        want[(d["clusters"]["cluster_of"] == c["index"]).numpy()] = viz.PALETTE[part.labels.numpy()]
    assert np.array_equal(colors, want)


def test_cached_bank_and_category(result, work, recording, capsys):
    """A second run loads the cached bank and gives the same clusters; ``category=`` selects, most confident first."""
    cat = result["clusters"][0]["category"]
    out = work / "out_cat"
    assert main(["segment-scene", str(recording), f"out={out}", f"category={cat}", *_args(work)]) == 0
    again = json.loads((out / "result.json").read_text())
    assert again["bank"]["loaded"] and again["bank"]["path"] == result["bank"]["path"]
    key = ("points", "category", "labels_sha256", "views", "scores")
    assert [[c[k] for k in key] for c in again["clusters"]] == [[c[k] for k in key] for c in result["clusters"]]
    sel = [again["clusters"][i] for i in again["selected"]]
    assert 0 in again["selected"] and all(c["category"] == cat for c in sel)
    assert len(sel) == sum(c["category"] == cat for c in again["clusters"])
    assert [c["confidence"] for c in sel] == sorted((c["confidence"] for c in sel), reverse=True)
    assert f"clusters of category {cat}" in capsys.readouterr().out


def _fails(capsys, argv, match: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("bishtorch segment-scene: ") and match in err, err
    assert err.count("\n") == 1, err                                    # one line
    return err


def test_errors(result, work, recording, path, capsys):
    # A corrupt file, a missing one: exit 2 with the file named, nothing written.
    bad = work / "corrupt.mcap"
    data = bytearray(recording.read_bytes())
    data[len(data) // 2:len(data) // 2 + 64] = bytes(64)
    bad.write_bytes(bytes(data))
    out = work / "never"
    _fails(capsys, ["segment-scene", str(bad), f"out={out}", *_args(work)], "corrupt.mcap")
    _fails(capsys, ["segment-scene", str(work / "nope.mcap"), f"out={out}", *_args(work)], "no such file")
    (work / "text.mcap").write_text("not an mcap file at all")
    _fails(capsys, ["segment-scene", str(work / "text.mcap"), f"out={out}", *_args(work)], "corrupt MCAP")
    # A category the bank lacks; a category no cluster has.
    _fails(capsys, ["segment-scene", str(recording), f"out={out}", "category=teapot", *_args(work)],
           "category='teapot' is not a category of the bank")
    missing = sorted(set(result["bank"]["categories"]) - {c["category"] for c in result["clusters"]})
    assert missing
    _fails(capsys, ["segment-scene", str(recording), f"out={out}", f"category={missing[0]}", *_args(work)],
           f"no cluster of category {missing[0]!r}")
    # A scan of the empty table: no cluster.
    empty = _record(work / "empty.mcap", [], path)
    _fails(capsys, ["segment-scene", str(empty), f"out={out}", *_args(work)], "no cluster found")
    assert not out.exists() or list(out.iterdir()) == []
    # Usage errors.
    _fails(capsys, ["segment-scene", *_args(work)], "expected one recording")
    _fails(capsys, ["segment-scene", str(recording), "nokey=1", *_args(work)], "nokey")


def test_configs_share_the_pipeline():
    """The demo's scene stages and segment-scene's are the same settings (the reproduction relies on it)."""
    from bishtorch.cli.demo import build_settings
    from bishtorch.cli.hydra_compose import compose
    from bishtorch.cli.settings import SegmentSceneCfg
    from bishtorch.config.convert import build
    from bishtorch.task import SceneStagesCfg

    demo, scene = compose("demo"), compose("scene")
    assert demo["scene"]["pipeline"] == scene["pipeline"]
    sc = build_settings(demo)[1]
    assert build(SegmentSceneCfg, scene).pipeline == SceneStagesCfg() == sc.pipeline
    cam = sc.scaled_camera()
    assert (cam.width, cam.height) == (320, 240) and abs(cam.fov_x_deg - sc.camera.fov_x_deg) < 1e-9
    assert sc.scan.poses_per_arc * len(sc.scan.elevations_deg) == 16


def test_demo_scene_reproduced_from_recording(tmp_path, capsys):
    out = tmp_path / "demo"
    cache = f"data.cache_dir={tmp_path / 'cache'}"
    small = ["scene.camera_scale=0.125", "scene.scan.poses_per_arc=3", "scene.scan.ik_starts=2",
             "scene.scan.ik_iters=60", "scene.pipeline.fusion.voxel_size=0.01"]
    assert main(["demo", *TINY, cache, f"out_dir={out}", *small]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["bank_objects"] == 7 and "point_accuracy" in summary          # the held-out part is unchanged
    sc = summary["scene"]
    assert [o["category"] for o in sc["objects"]] == ["cup", "hammer"]
    assert not {o["name"] for o in sc["objects"]} & set(summary["prototypes"]["cup"] + summary["prototypes"]["hammer"])
    assert sc["poses"] == 6 and sc["camera"]["width"] == 80 and len(sc["clusters"]) >= 1
    assert {"scan_path", "simulate", "record", "fuse", "clusters", "bish", "write"} <= set(sc["seconds"])
    for name in ("scene.png", "scene_segmented.ply", "scan.mcap"):
        assert (out / name).stat().st_size > 0 and str(out / name) in summary["files"]
    assert not list(out.glob(".*"))                                           # no temporary file left
    assert "scene: " in printed and "cluster0" in printed
    g = sc["grasp"]                                  # the task ran: planned, or a named failure, with its files
    # deterministic: at 80 x 60 from 6 poses the cup is not recognised, so the task fails at classification, named
    # (the full-size demo plans the handle grasp: bishtorch demo)
    assert (g["status"], g["cause"]) == ("failed", "classification") and "grasp: the cup by its handle" in printed
    for name in ("grasp.png", "grasp.mcap"):
        assert (out / name).stat().st_size > 0 and str(out / name) in summary["files"]
    derived = read_recording(out / "grasp.mcap").derived
    assert {"fused", "clusters", "parts"} <= set(derived) and ("grasp" in derived) == (g["status"] == "planned")
    rec = read_recording(out / "scan.mcap")
    assert len(rec) == 6 and rec.has_ground_truth and len(rec.derived["parts"]) == len(sc["clusters"])
    # segment-scene on the demo's recording: the same clusters and labels, with the bank the demo cached.
    seg_out = tmp_path / "seg"
    assert main(["segment-scene", str(out / "scan.mcap"), f"out={seg_out}", *TINY, cache, *FUSION,
                 "progress=false"]) == 0
    res = json.loads((seg_out / "result.json").read_text())
    assert res["bank"]["loaded"] and res["bank"]["path"] == sc["bank"]
    key = ("points", "category", "labels_sha256", "views", "scores", "centroid")
    assert [[c[k] for k in key] for c in res["clusters"]] == [[c[k] for k in key] for c in sc["clusters"]]
    parts = read_recording(seg_out / "segmented.mcap").derived["parts"]
    for a, b in zip(parts, rec.derived["parts"], strict=True):
        assert a.category == b.category and torch.equal(a.labels, b.labels) and torch.equal(a.points, b.points)


def test_bank_without_equals_bank_built_without(tmp_path):
    """The demo's held-out bank (the full bank minus one object, prototypes from the full distances) is the bank
    built from the other clouds."""
    from bishtorch.data.dataset import DataCfg, ObjectDataset
    from bishtorch.data.surfels import SurfelCfg
    from bishtorch.pipeline.bank import BankCfg, ImageBank
    from bishtorch.pipeline.render import RenderCfg
    from bishtorch.pipeline.segmenter import SegmenterCfg
    from bishtorch.task.bank import bank_without, build_bank

    ds = ObjectDataset.from_cfg(DataCfg(per_category=3, surfels=SurfelCfg(method="sample", num_points=300,
                                                                           half_diagonal_m=None, radius_rule="knn"),
                                        cache_dir=str(tmp_path), categories=["cup", "hammer"]))
    clouds = ds.clouds()
    seg = SegmenterCfg(render=RenderCfg(image_size=32), bank=BankCfg(k_proto=2))
    full, dist = build_bank(clouds, seg)
    for drop in ("cup_0001", "hammer_0000"):
        sub = bank_without(full, dist, [drop], seg.bank)
        want = ImageBank.build([c for c in clouds if c.name != drop], seg.views, seg.render, seg.bank)
        assert sub.object_names == want.object_names and sub.prototypes == want.prototypes
        assert torch.equal(sub.labels, want.labels) and sub.checksums == want.checksums
        assert all(torch.equal(a, b) for a, b in zip(sub.slabs_h, want.slabs_h, strict=True))
