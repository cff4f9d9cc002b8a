"""Fuzz, settings: values out of range, unknown modes and devices fail when the composed mapping is converted
(:func:`bishtorch.config.convert.build`), with the key path in the message, before anything runs."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.pointnet.config import TrainRunCfg
from bishtorch.cli.settings import DemoCfg, EvalCfg, SegmentSceneCfg
from bishtorch.config.convert import build
from bishtorch.errors import ConfigError
from tests.fuzz.counting import expect

CASES = [  # (settings class, key path, bad value)
    (EvalCfg, "render.image_size", 0), (EvalCfg, "render.image_size", -64), (EvalCfg, "render.image_size", 4),
    (EvalCfg, "render.focal", 0.0), (EvalCfg, "render.far", 0.05), (EvalCfg, "render.near", -1.0),
    (EvalCfg, "render.mode", "exact"), (EvalCfg, "render.depth_passes", 0), (EvalCfg, "render.max_radius_px", -1.0),
    (EvalCfg, "bank.k_proto", 0), (EvalCfg, "bank.k_data", -1), (EvalCfg, "bank.mode", "fast"),
    (EvalCfg, "bank.batch_clouds", 0), (EvalCfg, "bish.k_test", -3), (EvalCfg, "bish.k_test", 0),
    (EvalCfg, "bish.mode", "fast"), (EvalCfg, "bish.categorize", "both"), (EvalCfg, "bish.fusion", "crf"),
    (EvalCfg, "bish.graphcut_k", 0), (EvalCfg, "bish.graphcut_lambda", -0.5), (EvalCfg, "bish.max_bytes", 0),
    (EvalCfg, "views.kind", "icosahedron"), (EvalCfg, "views.num_views", 0), (EvalCfg, "device", "tpu"),
    (EvalCfg, "device", "cuda:x"), (EvalCfg, "device", "gpu"), (EvalCfg, "protocol.repetitions", 0),
    (EvalCfg, "protocol.folds", 1), (EvalCfg, "protocol.test_fraction", 1.5),
    (EvalCfg, "protocol.examples_per_category", -1), (DemoCfg, "device", "tpu"), (DemoCfg, "render.image_size", 0),
    (SegmentSceneCfg, "pipeline.clusters.min_cluster_size", -5), (SegmentSceneCfg, "pipeline.clusters.th_cl", 0.0),
    (SegmentSceneCfg, "pipeline.clusters.max_cluster_size", 10), (SegmentSceneCfg, "device", "npu"),
    (TrainRunCfg, "trainer.epochs", -1), (TrainRunCfg, "trainer.epochs", -7), (TrainRunCfg, "trainer.batch_size", 0),
    (TrainRunCfg, "trainer.lr", 0.0), (TrainRunCfg, "trainer.val_fraction", 1.0),
    (TrainRunCfg, "trainer.device", "tpu"),
    (TrainRunCfg, "repetitions", 0), (TrainRunCfg, "folds", 1), (TrainRunCfg, "workers", 0),
]


def _nested(path: str, value) -> dict:
    d: dict = value
    for k in reversed(path.split(".")):
        d = {k: d}
    return d


@pytest.mark.parametrize("cls,key,value", CASES, ids=[f"{c.__name__}-{k}={v}" for c, k, v in CASES])
def test_out_of_range(cls, key, value):
    with expect("settings", ConfigError, match=rf"^{key}: expected .*, got {value!r}"):
        build(cls, _nested(key, value))


POSITIVE = ["render.image_size", "bank.k_proto", "bank.k_data", "bish.k_test", "protocol.repetitions",
            "views.num_views", "bish.graphcut_k"]


@settings(max_examples=40, deadline=None)
@given(key=st.sampled_from(POSITIVE), value=st.integers(-10**6, 0))
def test_any_non_positive_size(key, value):
    with expect("settings", ConfigError, match=rf"^{key}: expected a number >= \d+, got {value}"):
        build(EvalCfg, _nested(key, value))


@settings(max_examples=20, deadline=None)
@given(value=st.text(max_size=8).filter(lambda s: s not in ("fidelity", "clean")))
def test_any_unknown_mode(value):
    with expect("settings", ConfigError, match=r"^bish\.mode: expected one of \['fidelity', 'clean'\]"):
        build(EvalCfg, {"bish": {"mode": value}})


def test_types_and_unknown_keys():
    for d, match in [({"render": {"image_size": "big"}}, "render.image_size: expected int"),
                     ({"render": {"imagesize": 64}}, r"render: unknown key\(s\) \['imagesize'\]"),
                     ({"bish": 3}, "bish: expected a mapping"), ({"device": None}, "device: must not be null")]:
        with expect("settings", ConfigError, match=match):
            build(EvalCfg, d)
