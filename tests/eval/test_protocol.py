"""Cross-validation protocol: the shared view store gives the same banks and predictions as building each fold
from scratch, folds resume, and a crashing fold is recorded without losing the others. The completeness protocol
(test clouds at a scan level, viewpoint filter) on a tiny simulated RD-like dataset gives what BishSegmenter.predict
gives on the partial cloud with the filter's mask, against the bank of the full clouds."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch

from bishtorch.config.convert import ConfigError, build
from bishtorch.data.dataset import DataCfg, ObjectDataset
from bishtorch.data.orient import yaw_cloud
from bishtorch.data.rd_sim import RDSimDataset
from bishtorch.data.surfels import SurfelCfg
from bishtorch.eval import protocol
from bishtorch.eval.protocol import (
    ProtocolCfg,
    build_view_store,
    evaluate_cloud,
    fold_bank,
    fold_path,
    run_cross_validation,
    run_fold,
)
from bishtorch.perception.viewpoint_filter import ViewFilterCfg, viewpoint_filter
from bishtorch.pipeline.bank import BankCfg, ImageBank
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.segmenter import BishCfg, BishSegmenter, SegmenterCfg
from bishtorch.pipeline.views import ViewsCfg
from bishtorch.provenance import read_json, write_json
from tests.eval import tiny_rd

CFG = SegmenterCfg(views=ViewsCfg(kind="fibonacci", num_views=8), render=RenderCfg(image_size=64))
RD_CFG = SegmenterCfg(views=ViewsCfg(kind="fibonacci", num_views=8), render=RenderCfg(image_size=48),
                      bank=BankCfg(k_proto=1))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    surf = SurfelCfg(method="sample", num_points=600, half_diagonal_m=None, radius_rule="knn")
    data = DataCfg(categories=["cup", "hammer"], per_category=4, surfels=surf,
                   cache_dir=str(tmp_path_factory.mktemp("surfels")))
    return ObjectDataset.from_cfg(data)


@pytest.fixture(scope="module")
def store(dataset):
    return build_view_store(dataset.clouds(), CFG)


def test_fold_bank_equals_a_bank_built_from_the_training_clouds(dataset, store):
    clouds = dataset.clouds()
    for fold in dataset.folds(4, seed=1):
        got = fold_bank(store, fold.train, CFG)
        want = ImageBank.build([clouds[i] for i in fold.train], CFG.views, CFG.render, CFG.bank)
        assert got.object_names == want.object_names
        assert got.prototypes == want.prototypes
        assert got.categories == want.categories
        assert torch.equal(got.labels, want.labels)
        assert torch.equal(got.image_object, want.image_object) and torch.equal(got.image_view, want.image_view)
        for a, b in zip((*got.slabs_h, *got.slabs_v), (*want.slabs_h, *want.slabs_v), strict=True):
            assert torch.equal(a, b)
        assert got.checksums == want.checksums


def test_evaluate_cloud_equals_predict(dataset, store):
    clouds = dataset.clouds()
    fold = dataset.folds(4, seed=0)[2]
    seg = BishSegmenter(fold_bank(store, fold.train, CFG), CFG)
    for obj in fold.test.tolist():
        res = evaluate_cloud(seg, store, clouds[obj], obj)
        want = seg.predict(clouds[obj])[0]
        assert res.record["predicted"] == want.category
        assert torch.equal(res.labels, want.labels)
        gt = clouds[obj].labels
        if want.category == clouds[obj].category:
            assert res.record["num_correct"] == int((want.labels == gt).sum())
        else:
            assert res.record["num_correct"] is None
        assert res.record["num_points"] == int((gt >= 0).sum())
        t = res.record["time_s"]
        assert t["total"] == pytest.approx(t["render"] + t["cut"] + t["categorize"] + t["segment"])


def test_yaw_protocol_equals_predict_on_the_turned_cloud(dataset, store):
    """protocol.yaw_deg: the test cloud turned, rendered and cut at test time, the bank unchanged; with the yaw
    search too. The records say the yaw and the kept turn; a run at yaw 0 without the search records neither."""
    clouds = dataset.clouds()
    fold = dataset.folds(4, seed=0)[1]
    for bish in (BishCfg(), BishCfg(yaw_search_deg=(0.0, -30.0))):
        cfg = dataclasses.replace(CFG, bish=bish)
        seg = BishSegmenter(fold_bank(store, fold.train, cfg), cfg)
        out = run_fold(store, dataset, fold, cfg, torch.device("cpu"), yaw_deg=30.0)
        for obj, rec in zip(fold.test.tolist(), out["clouds"], strict=True):
            (want,) = seg.predict(yaw_cloud(clouds[obj], 30.0))
            assert rec["predicted"] == want.category and rec["yaw_deg"] == 30.0 and rec["turn_deg"] == want.turn_deg
            res = evaluate_cloud(seg, store, clouds[obj], obj, yaw_deg=30.0)
            assert torch.equal(res.labels, want.labels)
    plain = run_fold(store, dataset, fold, CFG, torch.device("cpu"))
    assert all("yaw_deg" not in r and "turn_deg" not in r for r in plain["clouds"])


def test_protocol_yaw_is_checked():
    assert build(ProtocolCfg, {"yaw_deg": 22.5}).yaw_deg == 22.5
    with pytest.raises(ConfigError, match="yaw_deg"):
        build(ProtocolCfg, {"yaw_deg": 400})
    with pytest.raises(ConfigError, match="view_filter"):
        build(ProtocolCfg, {"yaw_deg": 10, "view_filter": True})


def test_resume_skips_finished_folds_and_records_a_crash(dataset, tmp_path, monkeypatch):
    proto = ProtocolCfg(folds=2, repetitions=2, examples_per_category=1)
    paths = run_cross_validation(dataset, CFG, proto, tmp_path, progress=False)
    assert [p.name for p in paths] == ["r00_f0.json", "r00_f1.json", "r01_f0.json", "r01_f1.json"]
    first = {p: p.read_text() for p in paths}
    tested = sorted(c["name"] for p in paths[:2] for c in json.loads(p.read_text())["clouds"])
    assert tested == sorted(dataset.names)                      # one repetition tests every object once
    assert sorted(p.name for p in (tmp_path / "examples").iterdir()) == ["cup_0000.npz", "hammer_0000.npz"]

    paths[1].unlink()                                           # interrupted: one fold missing
    calls = []
    real = protocol.run_fold
    monkeypatch.setattr(protocol, "run_fold", lambda *a, **k: calls.append(1) or real(*a, **k))
    run_cross_validation(dataset, CFG, proto, tmp_path, progress=False)
    assert len(calls) == 1
    assert {p: p.read_text() for p in paths if p != paths[1]} == {p: v for p, v in first.items() if p != paths[1]}
    redo, before = json.loads(paths[1].read_text()), json.loads(first[paths[1]])
    assert [c["predicted"] for c in redo["clouds"]] == [c["predicted"] for c in before["clouds"]]
    assert [c["num_correct"] for c in redo["clouds"]] == [c["num_correct"] for c in before["clouds"]]

    def boom(store, dataset, fold, *a, **k):
        if fold.test[0] == 0:
            raise RuntimeError("simulated crash")
        return real(store, dataset, fold, *a, **k)

    monkeypatch.setattr(protocol, "run_fold", boom)
    for p in paths:
        p.unlink()
    run_cross_validation(dataset, CFG, proto, tmp_path, progress=False)
    errors = {p.name: json.loads(p.read_text())["error"] for p in paths}
    crashed = [n for n, e in errors.items() if e is not None]
    assert crashed and all("simulated crash" in errors[n] for n in crashed)
    assert any(e is None for e in errors.values())              # the other folds still ran
    assert fold_path(tmp_path, 0, 0).is_file()


@pytest.fixture(scope="module")
def rd(tmp_path_factory):
    return tiny_rd(tmp_path_factory.mktemp("rd_sim"))


def test_completeness_protocol_matches_predict_on_the_partial_cloud(rd, tmp_path):
    full, half = RDSimDataset(rd, 1.0), RDSimDataset(rd, 0.5)
    proto = ProtocolCfg(folds=2, test_fraction=0.5, view_filter=True, examples_per_category=1)
    paths = run_cross_validation(full, RD_CFG, proto, tmp_path, progress=False)
    store = build_view_store(full.clouds(), RD_CFG)                      # the bank: the full clouds
    kept = []
    for path, fold in zip(paths, full.folds(2, seed=0), strict=True):
        rec = read_json(path)
        assert rec["error"] is None and rec["test_fraction"] == 0.5 and rec["view_filter"] is True
        assert rec["not_observed"] == [] and [c["name"] for c in rec["clouds"]] == [full.names[i] for i in fold.test]
        seg = BishSegmenter(fold_bank(store, fold.train, RD_CFG), RD_CFG)
        for obj, c in zip(fold.test.tolist(), rec["clouds"], strict=True):
            j = half.names.index(full.names[obj])
            cloud = half.cloud(j)
            flt = viewpoint_filter(cloud, half.scan_poses(), half.scene_map(j), ViewFilterCfg(), RD_CFG.views,
                                   RD_CFG.render)
            want = seg.predict(cloud, views=flt.mask)[0]
            assert c["predicted"] == want.category
            assert c["num_points"] == len(cloud) < len(full.cloud(obj))     # the partial cloud was tested
            if want.category == cloud.category:
                assert c["num_correct"] == int((want.labels == cloud.labels).sum())
            assert c["fraction"] == 0.5 and c["view_filter"] is True
            assert c["views_kept"] == int(flt.mask.sum()) and c["filter_fallback"] == flt.fallback
            assert 1 <= c["views_used"] <= c["views_kept"] <= 8
            t = c["time_s"]
            assert t["filter"] > 0 and t["total"] == pytest.approx(sum(v for k, v in t.items() if k != "total"))
            kept.append(c["views_kept"])
    assert min(kept) < 8                                                  # the filter did drop views
    ex = np.load(tmp_path / "examples" / "cup_0000.npz")
    assert len(ex["points"]) == len(half.cloud(0)) == len(ex["pred"])     # the example is the tested cloud


def test_completeness_options_at_full_level_keep_the_default_results(rd, tmp_path):
    full = RDSimDataset(rd, 1.0)
    base = run_cross_validation(full, RD_CFG, ProtocolCfg(folds=2), tmp_path / "a", progress=False)
    same = run_cross_validation(full, RD_CFG, ProtocolCfg(folds=2, test_fraction=1.0), tmp_path / "b",
                                progress=False)
    for pa, pb in zip(base, same, strict=True):
        a, b = read_json(pa), read_json(pb)
        assert "test_fraction" not in a and "not_observed" not in a and b["test_fraction"] == 1.0
        for ca, cb in zip(a["clouds"], b["clouds"], strict=True):
            assert "views_kept" not in ca and set(ca["time_s"]) == {"render", "cut", "categorize", "segment", "total"}
            assert {k: ca[k] for k in ("name", "predicted", "num_points", "num_correct")} == \
                {k: cb[k] for k in ("name", "predicted", "num_points", "num_correct")}
            assert cb["views_kept"] == 8 and cb["filter_fallback"] is False and cb["view_filter"] is False


def test_completeness_not_observed_and_errors(rd, dataset, tmp_path):
    shutil.copytree(rd, tmp_path / "rd")
    man = read_json(tmp_path / "rd" / "manifest.json")
    cup1 = next(o for o in man["objects"] if o["name"] == "cup_0001")
    cup1["levels"]["p050"] = {"frames": 3, "missing": True, "reason": "test"}
    write_json(tmp_path / "rd" / "manifest.json", man)
    paths = run_cross_validation(RDSimDataset(tmp_path / "rd", 1.0), RD_CFG,
                                 ProtocolCfg(folds=2, test_fraction=0.5), tmp_path / "run", progress=False)
    recs = [read_json(p) for p in paths]
    assert sorted(n for r in recs for n in r["not_observed"]) == ["cup_0001"]
    assert sorted(c["name"] for r in recs for c in r["clouds"]) == ["cup_0000", "hammer_0000", "hammer_0001"]
    with pytest.raises(ValueError, match="test_fraction"):
        ProtocolCfg(test_fraction=0.0)
    with pytest.raises(ValueError, match="scan levels"):
        run_cross_validation(dataset, CFG, ProtocolCfg(folds=2, view_filter=True), tmp_path / "x", progress=False)
