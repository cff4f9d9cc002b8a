"""Trainer: loss falls, checkpoints reload, resume == uninterrupted, transfer, the CLI end to end."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.pointnet import cli
from baselines.pointnet.config import TrainCfg, TransferCfg
from baselines.pointnet.data import ObjectCloudSource
from baselines.pointnet.evaluation import Predictions, fold_metrics
from baselines.pointnet.model import PointNetCfg, PointNetSeg
from baselines.pointnet.trainer import Trainer
from baselines.pointnet.transfer import load_modelnet40, load_trunk, pretrain
from tests.baselines import ToyDataset
from tests.conftest import one_torch_thread

TINY = PointNetCfg(width=0.125)


_one_thread = pytest.fixture(autouse=True)(one_torch_thread)


@pytest.fixture(scope="module")
def toy():
    return ToyDataset(per_category=6, num_points=200)


def _cfg(**kw) -> TrainCfg:
    base = dict(
        task="cls",
        epochs=2,
        batch_size=4,
        num_points=64,
        val_fraction=0.2,
        device="cpu",
        progress=False,
        plot=False,
        eval_batch_size=8,
    )
    base.update(kw)
    return TrainCfg(**base)


def _same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)


@pytest.mark.parametrize("task", ["cls", "seg"])
def test_loss_falls_on_tiny_overfit_set(toy, task):
    fold = toy.folds(3, 0)[0]
    tr = Trainer(
        toy,
        fold,
        _cfg(task=task, augment="none"),
        PointNetCfg(width=0.125, dropout_cls=0, dropout_seg=0),
        task=task,
    )
    batch = next(iter(torch.utils.data.DataLoader(tr.train_set, batch_size=4)))
    tr.model.train()
    losses = []
    for _ in range(12):
        tr.opt.zero_grad()
        loss, _, _ = tr.loss(batch)
        loss.backward()
        tr.opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.7 * losses[0], losses


def test_validation_split_inside_training_fold(toy):
    fold = toy.folds(3, 0)[1]
    tr = Trainer(toy, fold, _cfg(), TINY)
    assert set(tr.fit_idx) | set(tr.val_idx) == set(fold.train)
    assert not set(tr.val_idx) & set(fold.test) and len(tr.val_idx) > 0


def test_checkpoint_reloads_to_same_outputs(toy, tmp_path):
    fold = toy.folds(3, 0)[0]
    cfg = _cfg(epochs=1, checkpoint_dir=str(tmp_path))
    tr = Trainer(toy, fold, cfg, TINY)
    tr.fit()
    a = tr.predict(fold.test)
    x = torch.rand(3, 64, 3)
    ya = tr.net.eval()(x).logits
    again = Trainer(toy, fold, _cfg(epochs=1, checkpoint_dir=str(tmp_path), seed=5), TINY)  # other init
    again.load_best()
    torch.testing.assert_close(again.net.eval()(x).logits, ya)
    np.testing.assert_array_equal(again.predict(fold.test).cat_pred, a.cat_pred)
    assert (tmp_path / "log.csv").read_text().count("\n") == 2


@pytest.mark.parametrize("task", ["cls", "seg"])
def test_resume_equals_uninterrupted(toy, tmp_path, monkeypatch, task):
    fold = toy.folds(3, 0)[0]
    ref = Trainer(toy, fold, _cfg(task=task, epochs=3, checkpoint_dir=str(tmp_path / "ref")), TINY, task=task)
    ref_fit = ref.fit()

    crashed = Trainer(
        toy, fold, _cfg(task=task, epochs=3, checkpoint_dir=str(tmp_path / "run")), TINY, task=task
    )
    real = Trainer._train_epoch

    def crash_in_epoch_2(self, epoch, step0):
        if epoch == 1:
            raise KeyboardInterrupt("simulated interruption")
        return real(self, epoch, step0)

    monkeypatch.setattr(Trainer, "_train_epoch", crash_in_epoch_2)
    with pytest.raises(KeyboardInterrupt):
        crashed.fit()
    monkeypatch.setattr(Trainer, "_train_epoch", real)
    resumed = Trainer(
        toy, fold, _cfg(task=task, epochs=3, checkpoint_dir=str(tmp_path / "run")), TINY, task=task
    )
    res = resumed.fit()
    assert res.best_epoch == ref_fit.best_epoch
    strip = [{k: v for k, v in r.items() if k != "seconds"} for r in res.rows]
    assert strip == [{k: v for k, v in r.items() if k != "seconds"} for r in ref_fit.rows]
    _same_state(resumed.net.state_dict(), ref.net.state_dict())
    last_ref = torch.load(tmp_path / "ref" / "last.pt", weights_only=False)
    last_run = torch.load(tmp_path / "run" / "last.pt", weights_only=False)
    _same_state(last_run["model"], last_ref["model"])


def test_changed_settings_do_not_resume(toy, tmp_path):
    fold = toy.folds(3, 0)[0]
    Trainer(toy, fold, _cfg(epochs=1, checkpoint_dir=str(tmp_path)), TINY).fit()
    res = Trainer(toy, fold, _cfg(epochs=1, lr=0.01, checkpoint_dir=str(tmp_path)), TINY).fit()
    assert res.epochs_run == 1 and res.rows[0]["lr"] == 0.01


def test_seg_predictions_restricted_to_category(toy):
    fold = toy.folds(3, 0)[0]
    tr = Trainer(toy, fold, _cfg(task="seg", epochs=1, eval_points=50), TINY, task="seg")
    tr.fit()
    p = tr.predict(fold.test)
    space = tr.space
    for c, lab, gt in zip(p.cat_true, p.labels_pred, p.labels_true, strict=True):
        assert set(lab.tolist()) <= set(space.category_parts(int(c))) and lab.shape == gt.shape == (200,)
    m = fold_metrics(space, seg=p)
    assert 0 <= m["seg_acc"] <= 100 and m["seg_n_objects"] == len(fold.test)


def test_fold_metrics_uses_classifier_for_seg_accuracy(toy):
    space = ObjectCloudSource(toy).space
    cls = Predictions(np.array([3, 9]), np.array([0, 1]), np.array([0, 0]), [], [])
    seg = Predictions(
        np.array([9, 3]),
        np.array([1, 0]),
        np.array([1, 0]),
        [np.array([2, 3]), np.array([0, 1])],
        [np.array([2, 2]), np.array([0, 0])],
    )
    m = fold_metrics(space, cls, seg)
    assert m["cat_acc"] == 50.0 and m["seg_acc"] == 50.0 and m["seg_n_objects"] == 1  # only cloud 3 counts
    assert m["seg_acc_all_objects"] == 50.0 and m["confusion"] == [[1, 0], [1, 0]]


def test_transfer_copies_encoder_and_reinitialises_heads(toy, tmp_path):
    src = ObjectCloudSource(ToyDataset(per_category=4, num_points=100, seed=7), name="toy-source")
    state = pretrain(
        src,
        TransferCfg(source="procedural", epochs=1, val_fraction=0.25),
        _cfg(),
        TINY,
        "seg",
        tmp_path / "pre",
    )
    seg = PointNetSeg(5, 2, TINY)
    before = {k: v.clone() for k, v in seg.state_dict().items()}
    n = load_trunk(seg, state)
    after = seg.state_dict()
    enc = [k for k in after if k.startswith("encoder.")]
    assert n == len(enc) > 0
    assert all(torch.equal(after[k], state[k]) for k in enc)
    assert all(torch.equal(after[k], before[k]) for k in after if not k.startswith("encoder."))
    with pytest.raises(ValueError, match="no pre-trained tensor"):
        load_trunk(PointNetSeg(5, 2, PointNetCfg(width=0.25)), state)


def test_modelnet40_needs_h5py(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "h5py", None)  # as if not installed
    with pytest.raises(ImportError, match="h5py"):
        load_modelnet40(tmp_path)


def test_cli_tiny_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    args = [
        *_TINY_RUN[:6],  # tiny trainer and model, 2 folds of 6 procedural objects (plots on: curves are checked)
        "trainer.num_points=128",
        "trainer.eval_points=128",
        f"out_dir={out}",
    ]
    assert cli.main(args) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["method"] == "PointNet" and len(res["folds"]) == 2 and res["config"]["trainer"]["epochs"] == 2
    m = res["folds"][0]["metrics"]
    assert {"cat_acc", "seg_acc", "instance_miou", "class_miou", "confusion"} <= set(m)
    assert 0 <= res["summary"]["cat_acc"]["mean"] <= 100 and res["versions"]["torch"] == torch.__version__
    assert (out / "rep00" / "fold0" / "seg" / "curves.png").is_file()
    assert (out / "rep00" / "fold1" / "cls" / "log.csv").is_file()
    stamp = (out / "rep00" / "fold1" / "metrics.json").stat().st_mtime_ns
    assert cli.main(args) == 0  # finished folds are not run again
    assert (out / "rep00" / "fold1" / "metrics.json").stat().st_mtime_ns == stamp
    assert json.loads((out / "results.json").read_text())["summary"] == res["summary"]
    _check_run_folder(out, res, "PointNet")
    assert cli.main(args + ["+trainer.nope=1"]) == 2
    assert "trainer: unknown key(s) ['nope']" in capsys.readouterr().err


def _check_run_folder(out, res, method):
    """The run folder format of the evaluation runs: the summary agrees with the trainer's own metrics."""
    from bishtorch.eval.report import write_report
    from bishtorch.eval.summary import load_run

    run = load_run(out)
    assert run["method"] == method and run["table"] == "III" and run["status"] == "complete"
    s = run["summary"]
    assert s["complete"] and s["n_clouds"] == 6
    assert s["cat_acc"] == pytest.approx(res["repetitions"][0]["cat_acc"])
    if "seg_acc" in res["repetitions"][0]:
        assert s["seg_acc"] == pytest.approx(res["repetitions"][0]["seg_acc"])
    else:
        assert s["seg_acc"] is None  # no segmenter: no points counted
    write_report([out], out / "report", log=None)
    rows = json.loads((out / "report" / "results.json").read_text())
    mine = [r for r in rows if r["method"] == method and r["table"] == "III"]
    assert len(mine) == 1 and mine[0]["cat_acc"] == pytest.approx(s["cat_acc"])  # the report's row is this run


#: a seconds-long ``bishtorch train`` run: 2 folds of 6 procedural objects, 64 points, 1/8 widths
_TINY_RUN = (
    "trainer=tiny",
    "model=tiny",
    "repetitions=1",
    "folds=2",
    "data.categories=[cup,hammer]",
    "data.per_category=3",
    "trainer.num_points=64",
    "trainer.eval_points=64",
    "trainer.plot=false",
)


def test_cli_transfer_tiny(tmp_path):
    out = tmp_path / "tl"
    args = [
        *_TINY_RUN,
        "trainer.task=cls",
        "transfer.source=procedural",
        "transfer.per_category=2",
        "transfer.epochs=1",
        f"out_dir={out}",
    ]
    assert cli.main(args) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["method"] == "PointNet-TL"
    assert res["pretrain_source"]["cls"].startswith("procedural:seed=10000,")  # data seed 0 + offset 10,000
    assert (out / "pretrain" / "cls" / "best.pt").is_file() and "seg_acc" not in res["folds"][0]["metrics"]
    _check_run_folder(out, res, "PointNet-TL")


def test_early_stopping_restores_best_and_resumes_stopped(toy, tmp_path, monkeypatch):
    fold = toy.folds(3, 0)[0]
    scores = iter([(1.0, 50.0), (0.9, 60.0), (0.8, 55.0), (0.7, 58.0), (0.6, 59.0), (0.5, 90.0)])
    monkeypatch.setattr(Trainer, "_validate", lambda self: next(scores))  # (loss, acc): best at epoch 2
    best_states = {}
    real_fit_epoch = Trainer._train_epoch

    def train_epoch(self, epoch, step0):
        out = real_fit_epoch(self, epoch, step0)
        best_states[epoch + 1] = {k: v.clone() for k, v in self.net.state_dict().items()}
        return out

    monkeypatch.setattr(Trainer, "_train_epoch", train_epoch)
    cfg = _cfg(epochs=20, patience=3, checkpoint_dir=str(tmp_path))
    tr = Trainer(toy, fold, cfg, TINY)
    res = tr.fit()
    # epoch 2 is the best; epochs 3, 4 and 5 do not beat it: stop after 5 (epoch 6's 90 % is never seen)
    assert (res.best_epoch, res.epochs_run, res.best_val_acc) == (2, 5, 60.0)
    _same_state(tr.net.state_dict(), best_states[2])  # the best-validation weights are restored
    assert torch.load(tmp_path / "last.pt", weights_only=False)["epoch"] == 5
    # run again with the same settings: the stopped run is not continued (no further epoch is trained)
    monkeypatch.setattr(Trainer, "_train_epoch", lambda *a: pytest.fail("trained after early stop"))
    again = Trainer(toy, fold, cfg, TINY).fit()
    assert (again.best_epoch, again.epochs_run) == (2, 5)


def test_patience_needs_validation(toy):
    with pytest.raises(ValueError, match="patience"):
        Trainer(toy, toy.folds(3, 0)[0], _cfg(patience=2, val_fraction=0.0), TINY)
    with pytest.raises(ValueError, match="checkpoint_every"):
        Trainer(toy, toy.folds(3, 0)[0], _cfg(checkpoint_every=0), TINY)


def test_checkpoint_every_still_resumes_and_writes_the_last_epoch(toy, tmp_path):
    fold = toy.folds(3, 0)[0]
    Trainer(toy, fold, _cfg(epochs=3, checkpoint_every=2, checkpoint_dir=str(tmp_path)), TINY).fit()
    assert torch.load(tmp_path / "last.pt", weights_only=False)["epoch"] == 3  # the last epoch always
    res = Trainer(toy, fold, _cfg(epochs=5, checkpoint_every=2, checkpoint_dir=str(tmp_path)), TINY).fit()
    assert res.epochs_run == 5 and [r["epoch"] for r in res.rows] == [1, 2, 3, 4, 5]


def test_workers_give_the_same_run_as_one_process(tmp_path):
    base = list(_TINY_RUN)
    assert cli.main(base + [f"out_dir={tmp_path / 'one'}"]) == 0
    assert cli.main(base + ["workers=2", f"out_dir={tmp_path / 'two'}"]) == 0
    one, two = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("one", "two"))
    assert one["summary"] == two["summary"]
    for a, b in zip(one["folds"], two["folds"], strict=True):
        assert a["key"] == b["key"] and a["metrics"] == b["metrics"] and a["train"] == b["train"]
    # the records of the run (no checkpoints, no per-point predictions) copied for the repository
    import subprocess

    script = Path(__file__).resolve().parents[2] / "scripts" / "keep_run_records.py"
    subprocess.run([sys.executable, str(script), str(tmp_path / "one"), "--into", str(tmp_path / "kept")],
                   check=True, capture_output=True)
    kept = {p.relative_to(tmp_path / "kept" / "one").as_posix() for p in (tmp_path / "kept").rglob("*") if p.is_file()}
    assert {"run.json", "results.json", "summary.json", "folds/r00_f0.json", "rep00/fold1/metrics.json",
            "rep00/fold0/seg/log.csv"} <= kept
    assert not any(k.endswith((".pt", ".npz")) for k in kept)
    from bishtorch.eval.summary import load_run

    assert load_run(tmp_path / "kept" / "one")["summary"]["cat_acc"] == load_run(tmp_path / "one")["summary"]["cat_acc"]


def test_gpu_recipe_runs_tiny_on_cpu(tmp_path):
    """``trainer=gpu_paper workers=8`` (the paper's recipe on one GPU) at a tiny size on the CPU: the same
    code path (worker processes, checkpoint_every, AMP ignored off CUDA, the clouds read from a packed file as
    on the GPU machine) and the run-folder format."""
    from bishtorch.cli.hydra_compose import compose
    from bishtorch.config.convert import build
    from bishtorch.data.dataset import DataCfg, ObjectDataset
    from bishtorch.data.packed import pack_dataset

    out = tmp_path / "gpu"
    args = ["trainer=gpu_paper", *_TINY_RUN[1:], "trainer.device=cpu", "trainer.epochs=3", "trainer.batch_size=4",
            "workers=4", f"out_dir={out}"]
    data = build(DataCfg, compose("train", args)["data"])
    packed = pack_dataset(ObjectDataset.from_cfg(data), tmp_path / "clouds.npz", data.identity())
    assert cli.main([*args, f"data.packed={packed}"]) == 0
    res = json.loads((out / "results.json").read_text())
    tr = res["config"]["trainer"]
    assert (tr["amp"], tr["epochs"], tr["checkpoint_every"], tr["plot_every"]) == (True, 3, 50, 0)  # gpu_paper
    for k in range(2):
        for task in ("cls", "seg"):
            # checkpoint_every=50 > 3 epochs: only the last epoch is written, and the run resumed from it
            assert torch.load(out / "rep00" / f"fold{k}" / task / "last.pt", weights_only=False)["epoch"] == 3
    _check_run_folder(out, res, "PointNet")
