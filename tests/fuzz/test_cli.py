"""Fuzz, the command line: for every command, a bad setting, an unknown key or group option, a bad input file
ends as one line ``bishtorch <command>: ...`` on stderr and exit code 2, and nothing is written; ``--debug``
raises the error with its traceback instead."""

import hashlib
import io
import tarfile

import pytest

from bishtorch.cli.main import COMMANDS, main
from bishtorch.errors import BishtorchError
from tests.fuzz.counting import COUNTS, files_under

OFF = b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 0 2 3\n3 1 2 3\n"


def _psb(folder, sha: str | None = None, cut: float | None = None):
    """A made-up two-model labelled archive in the PSB layout (not PSB data), optionally with a wrong checksum in
    its manifest or cut short."""
    folder.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:xz") as tar:
        for cat in ("Cup", "Vase"):
            for name, data in ((f"LabeledDB_new/{cat}/1.off", OFF), (f"LabeledDB_new/{cat}/1_labels.txt",
                                                                      b"body\n1 2 3 4\n")):
                info = tarfile.TarInfo(name)
                info.size = len(data)
                tar.addfile(info, io.BytesIO(data))
    data = buf.getvalue()
    (folder / "LabeledDB_new.tar.xz").write_bytes(data[:int(cut * len(data))] if cut is not None else data)
    digest = sha or hashlib.sha256(OFF).hexdigest()
    rows = [f"1\t{cat}\t4\t4\t1\tbody:4\t{digest}" for cat in ("Cup", "Vase")]
    (folder / "manifest.tsv").write_text("id\tcategory\tn_vertices\tn_faces\tn_labels\tlabels\tsha256\n"
                                         + "\n".join(rows) + "\n")
    return folder / "LabeledDB_new.tar.xz"


def _bad_recording(folder):
    """A recording whose depth says 16UC1 but carries float32 data (decoded as garbage before)."""
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    from bishtorch.io.recording import write_recording
    from bishtorch.scene.depth import render_depth
    from tests.scene.boxes import box_scene, ring_poses
    from tests.scene.test_recording import CAM, _rewrite

    scan = render_depth(box_scene(((0.0, 0.0, 0.12, 0.08, 0.1),)), CAM, ring_poses(2, radius=0.8))
    good = write_recording(folder / "good.mcap", scan, None, CAM)

    def edit(t, i, m):
        if t != "/camera/depth":
            return m.data
        img = RawImage.FromString(m.data)
        img.encoding = "16UC1"
        return img.SerializeToString()
    return _rewrite(good, folder / "float_as_16uc1.mcap", edit=edit)


ARGS = {  # command -> [(argv, message)]; {tmp} is the test's folder, {rec} a recording with mislabelled depth
    "demo": [(["foo=1"], "Could not override 'foo'"), (["render.image_size=0"], "render.image_size: expected"),
             (["data=nope"], "Could not find 'data/nope'"), (["device=tpu"], "device: expected cpu"),
             (["bank.k_proto=0"], "bank.k_proto"), (["bish.mode=fast"], "bish.mode"),
             (["scene.camera_scale=0"], "scene.camera_scale must be positive"),
             (["data=psb", "data.psb_root={tmp}/cut/LabeledDB_new.tar.xz"], "cannot read archive"),
             (["data=psb", "data.psb_root={tmp}/sha/LabeledDB_new.tar.xz"], "wrong checksum")],
    "segment-scene": [([], "expected one recording, got 0"), (["{tmp}/none.mcap"], "no such file"),
                      (["{rec}"], "float_as_16uc1.mcap: /camera/depth frame 0"),
                      (["{rec}", "pipeline.clusters.min_cluster_size=-5"], "pipeline.clusters.min_cluster_size"),
                      (["{rec}", "foo=1"], "Could not override 'foo'"), (["{rec}", "views=nope"], "views/nope")],
    "grasp": [(["{rec}", "category=cup", "part=handle"], "/camera/depth frame 0"),
              (["{rec}", "task.max_grasps=-1"], "task"), (["{rec}", "bar=2"], "Could not override 'bar'"),
              (["a.mcap", "b.mcap"], "expected one recording, got 2")],
    "golden-check": [(["{tmp}/empty"], "no known set folder"), (["{tmp}/none"], "no folder"),
                     (["{tmp}", "--sets", "nope"], "unknown set")],
    "bench": [(["nope"], "unknown benchmark"), (["--device", "tpu"], "device: expected cpu")],
    "train": [(["foo=1"], "Could not override 'foo'"), (["trainer.epochs=-1"], "trainer.epochs: expected"),
              (["trainer=nope"], "trainer/nope"), (["repetitions=0"], "repetitions: expected"),
              (["trainer.device=tpu"], "trainer.device")],
    "evaluate": [(["foo=1"], "Could not override 'foo'"), (["data=nope"], "Could not find 'data/nope'"),
                 (["protocol.repetitions=0"], "protocol.repetitions"), (["render.image_size=-64"], "image_size"),
                 (["bish.k_test=-3"], "bish.k_test"), (["device=tpu"], "device"), (["bish.mode=fast"], "bish.mode"),
                 (["-m", "bish.k_test=-3,5"], "bish.k_test: expected a number >= 1, got -3")],
    "report": [(["{tmp}/none"], "no run"), (["{tmp}/torn"], "run.json: not valid JSON")],
    "rd-build": [(["foo=1"], "Could not override 'foo'"), (["counts={{cup: 0}}"], "counts: expected positive"),
                 (["camera.width=0"], "camera"), (["scan=nope"], "scan/nope")],
    "trials": [(["foo=1"], "Could not override 'foo'"), (["image_size=0"], "image_size"),
               (["camera=nope"], "camera/nope")],
}
CASES = [(cmd, argv, msg) for cmd, cases in ARGS.items() for argv, msg in cases]


def test_every_command_is_fuzzed():
    assert sorted(ARGS) == sorted(COMMANDS)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    _psb(root / "cut", cut=0.6)
    _psb(root / "sha", sha="0" * 64)
    (root / "empty").mkdir()
    (root / "torn" / "r1").mkdir(parents=True)
    (root / "torn" / "r1" / "run.json").write_text('{"table": "II", "dataset": {"na')
    return root, _bad_recording(root)


@pytest.mark.parametrize("cmd,argv,msg", CASES, ids=[f"{c}:{' '.join(a)}" for c, a, _ in CASES])
def test_one_line_exit_2_nothing_written(cmd, argv, msg, inputs, tmp_path, monkeypatch, capsys):
    root, rec = inputs
    argv = [a.format(tmp=root, rec=rec) for a in argv]
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("BISHTORCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    before = files_under(root)
    rc = main([cmd, *argv])
    err = capsys.readouterr().err
    prog = f"bishtorch {cmd}: " if cmd != "golden-check" else "golden-check: "
    assert rc == 2 and err.count(prog) == 1 and "Traceback" not in err, err   # progress bars may come before
    assert msg in err[err.index(prog):].split("\n")[0], err
    assert files_under(tmp_path) <= {"cache"} | {p for p in files_under(tmp_path) if p.startswith("cache/")}
    assert not [p for p in files_under(tmp_path) if not p.startswith("cache")], files_under(tmp_path)
    assert files_under(root) == before
    COUNTS[("cli", "exit 2, one line")] += 1


@pytest.mark.parametrize("cmd,argv", [("demo", ["render.image_size=0"]), ("evaluate", ["bish.k_test=-3"]),
                                      ("train", ["trainer.epochs=-1"])])
def test_debug_shows_the_traceback(cmd, argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(BishtorchError):
        main(["--debug", cmd, *argv])
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    with pytest.raises(BishtorchError):
        main([cmd, *argv])
    COUNTS[("cli", "traceback with --debug")] += 2
