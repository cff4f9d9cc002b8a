"""Simulated RD-like dataset on 4 tiny scans: build, files, manifest, labels against the ground-truth mesh, PLY round
trip, partial levels, the stored scan poses and fused scene maps, the cross-validation protocol running on the
reloaded dataset, and the ``bishtorch rd-build`` command."""

import shutil

import numpy as np
import pytest
import torch

from bishtorch.config.convert import build
from bishtorch.data.dataset import DataCfg, ObjectDataset
from bishtorch.data.rd_sim import (
    RD_SIM_NAME,
    RDSimDataset,
    SceneMap,
    level_dir,
    load_rd_clouds,
    read_labelled_ply,
    read_scene_map,
    write_labelled_ply,
)
from bishtorch.eval.protocol import ProtocolCfg, run_cross_validation
from bishtorch.io.clouds import read_point_cloud
from bishtorch.perception.clusters import ClusterCfg
from bishtorch.perception.fusion import FusionCfg
from bishtorch.pipeline.bank import BankCfg
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.segmenter import SegmenterCfg
from bishtorch.pipeline.views import ViewsCfg
from bishtorch.provenance import read_json, write_json
from bishtorch.scene.scan_path import ScanPathCfg, make_scan_path
from bishtorch.scene.tabletop import SceneCfg, make_scene
from bishtorch.sensor.camera import CameraCfg
from bishtorch.structures import SurfelCloud
from bishtorch.task.flow import ScenePipelineCfg
from bishtorch.task.rd_build import RDSimCfg, _place, _scene_groups, build_rd_dataset, default_rd_cfg, rd_objects
from tests.scene.boxes import closest_truth

CAM = CameraCfg.from_fov(80, 60, CameraCfg().fov_x_deg, min_range=0.4, max_range=2.0)
CFG = RDSimCfg(counts=(("cup", 2), ("hammer", 2)), seed=1, objects_per_scene=2, fractions=(0.5, 1.0),
               pipeline=ScenePipelineCfg(camera=CAM, fusion=FusionCfg(voxel_size=0.01),
                                         clusters=ClusterCfg(min_cluster_size=20)),
               scan=ScanPathCfg(poses_per_arc=3, ik_starts=2, ik_iters=60))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("rd_sim")
    path = make_scan_path(CFG.scan)
    return root, build_rd_dataset(root, CFG, path, progress=False), path


def test_manifest_and_files(built):
    root, man, path = built
    assert man["name"] == RD_SIM_NAME == "simulated RD-like" and read_json(root / "manifest.json") == man
    assert [o["name"] for o in man["objects"]] == ["cup_0000", "cup_0001", "hammer_0000", "hammer_0001"]
    assert man["scan"]["levels"] == {"p050": 3, "p100": 6} and man["scan"]["poses"] == len(path) == 6
    assert len({o["scene"] for o in man["objects"]}) == 2                # two objects per scene
    for o in man["objects"]:
        for key, n in man["scan"]["levels"].items():
            e = o["levels"][key]
            assert e["frames"] == n and not e["missing"], (o["name"], key, e)
            assert (root / e["file"]).is_file() and e["purity"] > 0.6   # tiny camera, half path: table bits
            assert sum(e["label_counts"]) == e["points"] >= 10  # MIN_POINTS


def test_reload_round_trip(built):
    root, man, _ = built
    ds = RDSimDataset(root, 1.0)
    assert ds.names == [o["name"] for o in man["objects"]] and ds.categories == ["cup", "hammer"]
    assert ds.label_names("cup") == ("body", "handle")
    clouds = load_rd_clouds(root, 1.0)
    for o, c in zip(man["objects"], clouds, strict=True):
        e = o["levels"]["p100"]
        assert isinstance(c, SurfelCloud) and c.name == o["name"] and c.category == o["category"]
        assert len(c) == e["points"] and torch.bincount(c.labels, minlength=len(c.label_names)).tolist() == \
            e["label_counts"]
        assert c.points.dtype == torch.float32 and c.labels.dtype == torch.long and bool((c.labels >= 0).all())
        torch.testing.assert_close(c.normals.norm(dim=1), torch.ones(len(c)))
        pts, colors, normals = read_point_cloud(root / e["file"])               # Open3D reads the same points
        np.testing.assert_allclose(pts, c.points.numpy().astype(np.float64), rtol=0, atol=0)
        assert normals is not None and colors is not None
    half = RDSimDataset(root, 0.5)
    assert half.names == ds.names and half.cloud(0).name == ds.cloud(0).name
    with pytest.raises(ValueError, match="no level"):
        RDSimDataset(root, 0.75)
    assert RDSimDataset(root, 1.0, categories=["hammer"]).names == ["hammer_0000", "hammer_0001"]
    assert [m.name for m in ds.meshes] == ds.names


def test_data_cfg_source_rd_sim(built):
    root, _, _ = built
    data = build(DataCfg, {"source": "rd_sim", "rd_root": str(root), "rd_fraction": 0.5, "categories": ["cup"]})
    ds = ObjectDataset.from_cfg(data)
    assert isinstance(ds, RDSimDataset) and isinstance(ds, ObjectDataset)
    assert ds.names == ["cup_0000", "cup_0001"] and ds.fraction == 0.5
    assert torch.equal(ds.cloud(1).labels, RDSimDataset(root, 0.5).cloud(1).labels)
    with pytest.raises(ValueError, match="rd_root"):
        ObjectDataset.from_cfg(DataCfg(source="rd_sim"))


def test_missing_objects_are_skipped(built, tmp_path):
    root, man, _ = built
    shutil.copytree(root, tmp_path / "rd")
    man["objects"][1]["levels"]["p050"] = {"frames": 3, "missing": True, "reason": "test"}
    write_json(tmp_path / "rd" / "manifest.json", man)
    half = RDSimDataset(tmp_path / "rd", 0.5)
    assert half.missing == ["cup_0001"] and half.names == ["cup_0000", "hammer_0000", "hammer_0001"]
    assert len(RDSimDataset(tmp_path / "rd", 1.0)) == 4
    man["name"] = "RD"
    write_json(tmp_path / "rd" / "manifest.json", man)
    with pytest.raises(ValueError, match="not a simulated RD-like"):
        RDSimDataset(tmp_path / "rd", 1.0)


def test_labels_match_ground_truth(built):
    """Scene re-made from the manifest: each point's label is the label of the nearest mesh face (mostly)."""
    root, man, _ = built
    ds = RDSimDataset(root, 1.0)
    meshes = {m.name: m for m in rd_objects(CFG)}
    for k in sorted({o["scene"] for o in man["objects"]}):
        objs = sorted((o for o in man["objects"] if o["scene"] == k), key=lambda o: o["object_id"])
        assert [o["name"] for o in objs] == objs[0]["scene_objects"]
        scene = make_scene([meshes[n] for n in objs[0]["scene_objects"]], objs[0]["scene_seed"], CFG.scene)
        for o in objs:
            np.testing.assert_allclose(scene.objects[o["object_id"] - 1].pose, np.array(o["pose"]))
            c = ds.cloud(ds.names.index(o["name"]))
            d, oid, lab = closest_truth(scene, c.points)
            assert float((oid == o["object_id"]).double().mean()) > 0.95
            assert float((lab == c.labels).double().mean()) > 0.9
            assert float(d.median()) < 0.01


def test_ply_round_trip_exact(tmp_path):
    g = torch.Generator().manual_seed(0)
    n = 57
    cloud = SurfelCloud("x", "jug", torch.randn(n, 3, generator=g), torch.nn.functional.normalize(
        torch.randn(n, 3, generator=g), dim=1), torch.rand(n, generator=g), torch.randint(-1, 3, (n,), generator=g),
        ("body", "handle", "cap"))
    back = read_labelled_ply(write_labelled_ply(tmp_path / "a" / "x.ply", cloud))
    assert back.category == "jug" and back.label_names == cloud.label_names and back.name == "x"
    for a in ("points", "normals", "radii", "labels"):
        assert torch.equal(getattr(back, a), getattr(cloud, a)), a
    (tmp_path / "bad.ply").write_bytes(b"not a ply")
    with pytest.raises(ValueError, match="not a PLY"):
        read_labelled_ply(tmp_path / "bad.ply")
    with pytest.raises(FileNotFoundError):
        read_labelled_ply(tmp_path / "none.ply")


def test_cfg_and_groups():
    cfg = default_rd_cfg()
    assert sum(n for _, n in cfg.counts) == 34 and dict(cfg.counts) == {"jug": 10, "hammer": 7, "fourleg": 8,
                                                                         "cup": 9}
    assert cfg.pipeline.camera == CameraCfg() and cfg.scan == ScanPathCfg()   # the yaml files = the defaults
    assert _scene_groups(5, RDSimCfg()) == [[0], [1], [2], [3], [4]]
    pairs = _scene_groups(5, RDSimCfg(objects_per_scene=2))
    assert sorted(i for g in pairs for i in g) == list(range(5)) and [len(g) for g in pairs].count(2) == 2
    assert level_dir(0.25) == "p025" and level_dir(1.0) == "p100"
    # A pair that does not fit on the table together is placed as two single-object scenes.
    hammers = rd_objects(RDSimCfg(counts=(("hammer", 2),)))
    small = SceneCfg(placement_size=(0.36, 0.36))          # one hammer (r <= 0.17 m) fits, two do not
    placed = _place(hammers, [0, 1], 5, small)
    assert [g for g, _ in placed] == [[0], [1]] and all(len(sc.objects) == 1 for _, sc in placed)
    cups = rd_objects(RDSimCfg(counts=(("cup", 2),)))
    assert [g for g, _ in _place(cups, [0, 1], 5, SceneCfg())] == [[0, 1]]
    for bad in (dict(objects_per_scene=3), dict(fractions=(0.0,)), dict(keep="all"), dict(counts=(("mug", 1),))):
        with pytest.raises(ValueError):
            RDSimCfg(**bad)


def test_protocol_runs_on_it(built, tmp_path):
    root, _, _ = built
    cfg = SegmenterCfg(views=ViewsCfg(kind="fibonacci", num_views=8), render=RenderCfg(image_size=48),
                       bank=BankCfg(k_proto=1))
    paths = run_cross_validation(RDSimDataset(root, 1.0), cfg, ProtocolCfg(folds=2), tmp_path, progress=False)
    recs = [read_json(p) for p in paths]
    assert all(r["error"] is None for r in recs)
    assert sorted(c["name"] for r in recs for c in r["clouds"]) == ["cup_0000", "cup_0001", "hammer_0000",
                                                                     "hammer_0001"]


def test_scan_poses_and_scene_maps(built):
    """Per level: the scan poses are the path's first frames, the stored map is the fused scene (it holds the
    object's cloud points) and objects of one scene share it."""
    root, man, path = built
    for f, key in ((0.5, "p050"), (1.0, "p100")):
        ds = RDSimDataset(root, f)
        n = man["scan"]["levels"][key]
        torch.testing.assert_close(ds.scan_poses(), path.camera_poses.double()[:n], rtol=0, atol=1e-12)
        files = {}
        for i, o in enumerate(ds.records):
            e = o["levels"][key]
            m = ds.scene_map(i)
            assert isinstance(m, SceneMap) and e["map"] == f"maps/{key}/scene_{o['scene']:03d}.npz"
            assert m.points.shape == (e["map_points"], 3) and m.radii.shape == (e["map_points"],)
            assert m.points.dtype == torch.float32 and bool((m.radii > 0).all())
            c = ds.cloud(i)
            assert bool((c.points[:, None] == m.points[None]).all(-1).any(1).all())   # the cloud is cut from it
            files.setdefault(e["map"], []).append(o["name"])
            assert ds.scene_map(i) is m                                         # cached
        assert sorted(len(v) for v in files.values()) == [2, 2]               # two objects per scene
        assert ds.at_level(f) is ds and ds.at_level(0.5).fraction == 0.5
    full = read_scene_map(root / "maps" / "p100" / "scene_000.npz")
    half = read_scene_map(root / "maps" / "p050" / "scene_000.npz")
    assert len(half.points) < len(full.points)                             # half the path, less of the scene
    with pytest.raises(FileNotFoundError):
        read_scene_map(root / "maps" / "nothing.npz")
    np.savez(root / "bad.npz", points=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="radii"):
        read_scene_map(root / "bad.npz")


def test_rd_build_command(tmp_path, capsys):
    from bishtorch.cli.main import main

    out = tmp_path / "rd"
    args = ["rd-build", f"out={out}", "counts={cup: 1}", "fractions=[1.0]", "scan.poses_per_arc=2", "scan.ik_starts=2",
            "scan.ik_iters=60", "camera.width=80", "camera.height=60", "camera.fx=71.3", "camera.fy=71.3",
            "camera.cx=40", "camera.cy=30", "progress=false"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "simulated RD-like dataset: 1 objects, 4 scan poses" in printed and "p100 (4 frames): 1/1 objects" in printed
    man = read_json(out / "manifest.json")
    assert man["name"] == RD_SIM_NAME and man["cfg"]["counts"] == [["cup", 1]] and man["cfg"]["pipeline"]["camera"][
        "width"] == 80
    assert (out / man["objects"][0]["levels"]["p100"]["map"]).is_file()
    assert main(["rd-build", f"out={out}", "keep=all"]) == 2
    assert "keep" in capsys.readouterr().err
    assert main(["rd-build", f"out={out}", "counts={cup: 0}"]) == 2
    assert "positive" in capsys.readouterr().err
