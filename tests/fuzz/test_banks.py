"""Fuzz, saved banks, caches and run folders: a flipped byte anywhere, a torn file, another schema, a payload
missing a key, bad JSON settings, label images fewer than slabs are named errors (:class:`BankChecksumError` /
:class:`BankMismatchError`, :class:`ChecksumError`), never a bank that predicts with other tensors; an unsealed
bank of format 1 still loads; the bank cache rebuilds a damaged file. The interruption test: a resumable
evaluation killed between folds, a fold file torn, the resume recomputes exactly that fold."""

import io
import json
import os
import signal
import subprocess
import sys
import textwrap

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bishtorch.errors import ChecksumError, FileFormatError
from bishtorch.pipeline.bank import BankCfg, BankChecksumError, BankMismatchError, ImageBank
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.views import ViewsCfg
from bishtorch.provenance import read_json, write_json
from tests.fuzz.counting import count, expect
from tests.fuzz.test_ops_pipeline import CFG, SURF

FAST = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def bank_file(tmp_path_factory):
    from bishtorch.data.procedural import make_object
    from bishtorch.data.surfels import mesh_to_surfels

    clouds = [mesh_to_surfels(make_object(c, 0, f"{c}_0"), SURF) for c in ("cup", "hammer")]
    bank = ImageBank.build(clouds, CFG.views, CFG.render, CFG.bank)
    return bank.save(tmp_path_factory.mktemp("bank") / "bank.pt"), bank


def _payload(bank: ImageBank) -> dict:
    """The format-1 payload (an unsealed torch file, as written before banks were sealed)."""
    return {"format": 1, "categories": bank.categories, "label_names": bank.label_names,
            "object_names": bank.object_names, "object_category": bank.object_category,
            "image_object": bank.image_object, "image_view": bank.image_view, "labels": bank.labels,
            "slabs_h": tuple(bank.slabs_h), "slabs_v": tuple(bank.slabs_v), "prototypes": bank.prototypes,
            "settings": json.dumps(bank.settings, sort_keys=True), "checksums": bank.checksums}


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


@FAST
@given(where=st.floats(0, 1, exclude_max=True), bit=st.integers(0, 7))
def test_flipped_bit_anywhere(bank_file, tmp_path, where, bit):
    path, _ = bank_file
    data = bytearray(path.read_bytes())
    data[int(where * len(data))] ^= 1 << bit
    with expect("banks", BankMismatchError, match="bad.pt: "):      # the checksum, or a damaged header
        ImageBank.load(_write(tmp_path / "bad.pt", bytes(data)))


@FAST
@given(cut=st.floats(0, 1, exclude_max=True))
def test_torn_anywhere(bank_file, tmp_path, cut):
    path, _ = bank_file
    data = path.read_bytes()
    with expect("banks", BankMismatchError, match="bad.pt: "):
        ImageBank.load(_write(tmp_path / "bad.pt", data[:int(cut * len(data))]))


def test_payload_flip_names_the_checksum(bank_file, tmp_path):
    path, _ = bank_file
    data = bytearray(path.read_bytes())
    data[-100] ^= 1
    with expect("banks", BankChecksumError, match="does not match its checksum.*delete it to rebuild"):
        ImageBank.load(_write(tmp_path / "bad.pt", bytes(data)))
    head = bytes(data).split(b"\n", 2)
    other = json.loads(head[1]) | {"schema": 99}
    with expect("banks", BankChecksumError, match="schema 99, expected a image bank of schema 2: rebuild it"):
        ImageBank.load(_write(tmp_path / "bad.pt", b"\n".join([head[0], json.dumps(other).encode(), head[2]])))
    assert issubclass(BankChecksumError, ChecksumError) and issubclass(BankChecksumError, FileFormatError)


def _legacy(tmp_path, p: dict):
    buf = io.BytesIO()
    torch.save(p, buf)
    return _write(tmp_path / "old.pt", buf.getvalue())


def test_format_1_still_loads(bank_file, tmp_path):
    _, bank = bank_file
    old = ImageBank.load(_legacy(tmp_path, _payload(bank)), CFG.views, CFG.render, CFG.bank)
    assert torch.equal(old.labels, bank.labels) and old.prototypes == bank.prototypes
    count("banks", "result (format 1 loaded)")


@pytest.mark.parametrize("edit,match", [
    (lambda p: p.pop("labels"), r"lacks \['labels'\]: rebuild it"),
    (lambda p: p.pop("checksums"), r"lacks \['checksums'\]"),
    (lambda p: p.update(settings="{views: not json"), "not a consistent image bank"),
    (lambda p: p.update(settings="[1, 2]"), "inconsistent image bank"),
    (lambda p: p.update(labels=p["labels"][:-3]), r"inconsistent image bank .*'labels': \d+"),
    (lambda p: p.update(slabs_v=tuple(t[:-1] for t in p["slabs_v"])), "inconsistent image bank .*'slabs_v'"),
    (lambda p: p.update(checksums=p["checksums"][:1]), "1 checksums"),
    (lambda p: p.update(label_names=["body"]), "not a consistent image bank"),
    (lambda p: p.update(format=7), "unknown bank format 7: rebuild it"),
])
def test_legacy_payloads(bank_file, tmp_path, edit, match):
    _, bank = bank_file
    p = _payload(bank)
    edit(p)
    with expect("banks", BankMismatchError, match=match):
        ImageBank.load(_legacy(tmp_path, p))


def test_other_settings_named(bank_file):
    path, _ = bank_file
    with expect("banks", BankMismatchError, match=r"bank built with render.image_size=32, requested "
                                                  r"render.image_size=48"):
        ImageBank.load(path, CFG.views, RenderCfg(image_size=48), CFG.bank)
    with expect("banks", BankMismatchError, match="bank.k_proto=1, requested bank.k_proto=2"):
        ImageBank.load(path, CFG.views, CFG.render, BankCfg(k_proto=2))
    with expect("banks", BankMismatchError, match="views.num_views=4, requested views.num_views=8"):
        ImageBank.load(path, ViewsCfg(kind="fibonacci", num_views=8), CFG.render, CFG.bank)


@pytest.mark.parametrize("edit", ["torn", "flipped", "edited", "not json"])
def test_sealed_json(tmp_path, edit):
    path = write_json(tmp_path / "f.json", {"a": [1, 2.5, float("nan")], "b": {"c": "d"}}, seal=3)
    assert read_json(path, seal=3)["b"] == {"c": "d"}
    text = path.read_text()
    bad = {"torn": text[:len(text) // 2], "flipped": text.replace("2.5", "2.6"), "not json": "\x00\x01",
           "edited": text.replace('"d"', '"e"')}[edit]
    path.write_text(bad)
    cls = FileFormatError if edit in ("torn", "not json") else ChecksumError
    with expect("banks", cls, match="f.json: "):
        read_json(path, seal=3)


def test_sealed_json_other_schema(tmp_path):
    path = write_json(tmp_path / "f.json", {"a": 1}, seal=1)
    with expect("banks", ChecksumError, match="schema 1, this version reads schema 2"):
        read_json(path, seal=2)


# ------------------------------------------------------------------------------------- the interruption test

RUN = textwrap.dedent("""
    import sys, time
    from bishtorch.data.dataset import DataCfg, ObjectDataset
    from bishtorch.data.surfels import SurfelCfg
    from bishtorch.eval import protocol
    from bishtorch.eval.protocol import ProtocolCfg, run_cross_validation
    from tests.fuzz.test_ops_pipeline import CFG

    surf = SurfelCfg(method="sample", num_points=300, half_diagonal_m=None, radius_rule="knn")
    data = DataCfg(categories=["cup", "hammer"], per_category=2, surfels=surf, cache_dir=sys.argv[2])
    real = protocol.run_fold
    def slow(*a, **k):                      # the second fold waits to be killed
        out = real(*a, **k)
        if protocol.fold_path(sys.argv[1], 0, 0).is_file():
            print("one fold done", flush=True)
            time.sleep(600)
        return out
    protocol.run_fold = slow if sys.argv[3] == "kill" else real
    run_cross_validation(ObjectDataset.from_cfg(data), CFG, ProtocolCfg(folds=2), sys.argv[1], progress=False)
""")


def test_kill_tear_resume(tmp_path):
    """Kill a resumable run after its first fold, tear that fold file, resume: the torn fold is recomputed (a
    warning names the file), equal to the one a clean run writes, and no fold is lost."""
    from bishtorch.eval.protocol import fold_path

    env = {**os.environ, "PYTHONPATH": os.getcwd(), "OMP_NUM_THREADS": "1"}
    run, cache = tmp_path / "run", tmp_path / "cache"
    cmd = [sys.executable, "-c", RUN, str(run), str(cache)]
    proc = subprocess.Popen([*cmd, "kill"], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "one fold done"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    f0, f1 = fold_path(run, 0, 0), fold_path(run, 0, 1)
    assert f0.is_file() and not f1.exists()                     # killed in the second fold
    whole = json.loads(f0.read_text())
    f0.write_text(f0.read_text()[:200])                         # torn
    res = subprocess.run([*cmd, "resume"], env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "recomputing the fold of a damaged file" in res.stderr and str(f0) in res.stderr
    redo = read_json(f0, seal=1)
    strip = lambda d: [{k: v for k, v in c.items() if k != "time_s"} for c in d["clouds"]]  # noqa: E731
    assert strip(redo) == strip(whole) and read_json(f1, seal=1)["error"] is None
    count("banks", "result (torn fold recomputed)")


def test_bank_cache_rebuilds_a_damaged_file(tmp_path, capsys):
    """The bank cache (``$BISHTORCH_CACHE/banks``): a damaged cached bank is named on stderr and rebuilt; an
    older unsealed one (format 1) is loaded as it is."""
    from bishtorch.data.dataset import DataCfg
    from bishtorch.task.bank import bank_cache_path, segmenter_for

    data = DataCfg(categories=["cup", "hammer"], per_category=1, surfels=SURF, cache_dir=str(tmp_path))
    seg, info = segmenter_for(data, CFG, torch.device("cpu"))
    path = bank_cache_path(data, CFG)
    assert not info["loaded"] and path.is_file()
    data_bytes = bytearray(path.read_bytes())
    data_bytes[len(data_bytes) // 2] ^= 0x10
    path.write_bytes(bytes(data_bytes))
    again, info = segmenter_for(data, CFG, torch.device("cpu"))
    assert not info["loaded"] and "rebuilding the image bank" in capsys.readouterr().err
    assert torch.equal(again.bank.labels, seg.bank.labels)
    _legacy(tmp_path, _payload(seg.bank)).replace(path)
    old, info = segmenter_for(data, CFG, torch.device("cpu"))
    assert info["loaded"] and torch.equal(old.bank.labels, seg.bank.labels)
    count("banks", "result (damaged cache rebuilt)")


def test_surfel_cache_recomputes_a_damaged_entry(tmp_path):
    from bishtorch.data.cache import SurfelCache
    from bishtorch.data.procedural import make_object

    cache, mesh = SurfelCache(tmp_path), make_object("cup", 0, "cup_0")
    first = cache.get_or_compute(mesh, SURF)
    (entry,) = (tmp_path / "surfels").iterdir()
    for damage in (lambda b: b[: len(b) // 2], lambda b: b[:200] + bytes([b[200] ^ 1]) + b[201:]):
        entry.write_bytes(damage(entry.read_bytes()))
        again = cache.get_or_compute(mesh, SURF)
        assert torch.equal(again.points, first.points) and torch.equal(again.labels, first.labels)
        count("banks", "result (damaged surfel cache recomputed)")


@pytest.mark.parametrize("damage", ["torn metrics", "not json", "torn predictions", "other key"])
def test_pointnet_fold_files(tmp_path, damage):
    """``bishtorch train``'s finished folds: a torn ``metrics.json`` or ``predictions.npz`` means the fold runs
    again (never a crash on resume)."""
    import numpy as np

    from baselines.pointnet.cli import _done_fold, _save_predictions
    from baselines.pointnet.evaluation import Predictions

    p = Predictions(np.arange(3), np.zeros(3, np.int64), np.ones(3, np.int64), [], [])
    _save_predictions(tmp_path / "predictions.npz", p, None)
    write_json(tmp_path / "metrics.json", {"key": "k", "cat_acc": 50.0})
    assert _done_fold(tmp_path, "k")["cat_acc"] == 50.0
    m, z = tmp_path / "metrics.json", tmp_path / "predictions.npz"
    {"torn metrics": lambda: m.write_text(m.read_text()[:9]), "not json": lambda: m.write_bytes(b"\xff\x00"),
     "torn predictions": lambda: z.write_bytes(z.read_bytes()[:40]), "other key": lambda: None}[damage]()
    assert _done_fold(tmp_path, "k" if damage != "other key" else "k2") is None
    count("banks", "result (damaged PointNet fold run again)")
