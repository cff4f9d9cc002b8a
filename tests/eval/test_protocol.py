"""Cross-validation protocol: the shared view store gives the same banks and predictions as building each fold
from scratch, folds resume, and a crashing fold is recorded without losing the others."""

import json

import pytest
import torch

from bishtorch.data.dataset import DataCfg, ObjectDataset
from bishtorch.data.surfels import SurfelCfg
from bishtorch.eval import protocol
from bishtorch.eval.protocol import (
    ProtocolCfg,
    build_view_store,
    evaluate_cloud,
    fold_bank,
    fold_path,
    run_cross_validation,
)
from bishtorch.pipeline.bank import ImageBank
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.pipeline.views import ViewsCfg

CFG = SegmenterCfg(views=ViewsCfg(kind="fibonacci", num_views=8), render=RenderCfg(image_size=64))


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
