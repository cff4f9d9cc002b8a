"""``bishtorch train [overrides]``: PointNet / PointNet-TL over repeated k-fold cross-validation (Table III).

Composes ``configs/train.yaml`` with Hydra overrides, converts it into :class:`TrainRunCfg` and calls
:func:`run`, which tests call directly. Multi-GPU / multi-node: ``torchrun --nproc_per_node=N -m bishtorch
train ...`` (NCCL on CUDA, gloo on CPU; rank 0 writes every file).

Output folder (also a run folder of :mod:`bishtorch.eval`, so ``bishtorch report`` puts it in Table III)::

    run.json, folds/rXX_fY.json  the evaluation runs' format: per test cloud its true and predicted category,
                                 labelled points and points right; summary.json (bishtorch.eval.summary)
    results.json                 resolved config, versions, device, seeds, per-fold and summary metrics
    pretrain/<task>/             pre-training checkpoints (transfer learning)
    rep<r>/fold<k>/<task>/       last.pt, best.pt, log.csv, curves.png
    rep<r>/fold<k>/metrics.json  the fold's test metrics (a fold with this file is not run again)
    rep<r>/fold<k>/predictions.npz
"""

import dataclasses
import functools
import json
import logging
import os
import platform
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm.auto import tqdm

from baselines.pointnet.config import TRANSFER_NEUTRAL, TrainRunCfg, settings_key
from baselines.pointnet.curves import plot_run_curves
from baselines.pointnet.data import ObjectCloudSource
from baselines.pointnet.evaluation import Predictions, fold_metrics
from baselines.pointnet.trainer import Trainer, _seed_of, resolve_train_device
from baselines.pointnet.transfer import build_source, load_trunk, pretrain
from bishtorch.config.convert import to_dict
from bishtorch.data.dataset import ObjectDataset
from bishtorch.eval.summary import write_summary
from bishtorch.provenance import git_commit, metadata, read_json, write_bytes, write_json

log = logging.getLogger(__name__)

__all__ = ["main", "run"]

_SUMMARY_KEYS = (
    "cat_acc",
    "seg_acc",
    "seg_acc_per_object",
    "seg_acc_all_objects",
    "instance_miou",
    "class_miou",
)


def _write_json(path: Path, obj) -> None:
    write_bytes(path, json.dumps(obj, indent=1, default=float).encode())


def _save_predictions(path: Path, cls: Predictions | None, seg: Predictions | None) -> None:
    arrays = {}
    for tag, p in (("cls", cls), ("seg", seg)):
        if p is None:
            continue
        arrays[f"{tag}_index"], arrays[f"{tag}_cat_true"], arrays[f"{tag}_cat_pred"] = (
            p.index,
            p.cat_true,
            p.cat_pred,
        )
        if p.labels_true:
            arrays[f"{tag}_lengths"] = np.array([len(x) for x in p.labels_true], np.int64)
            arrays[f"{tag}_labels_true"] = np.concatenate(p.labels_true).astype(np.int64)
            arrays[f"{tag}_labels_pred"] = np.concatenate(p.labels_pred).astype(np.int64)
    import io

    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes(path, buf.getvalue())


def _load_predictions(path: Path) -> tuple[Predictions | None, Predictions | None]:
    out = []
    with np.load(path) as z:
        for tag in ("cls", "seg"):
            if f"{tag}_index" not in z:
                out.append(None)
                continue
            lt, lp = [], []
            if f"{tag}_lengths" in z:
                cuts = np.cumsum(z[f"{tag}_lengths"])[:-1]
                lt, lp = np.split(z[f"{tag}_labels_true"], cuts), np.split(z[f"{tag}_labels_pred"], cuts)
            out.append(Predictions(z[f"{tag}_index"], z[f"{tag}_cat_true"], z[f"{tag}_cat_pred"], lt, lp))
    return out[0], out[1]


def _concat(preds: list[Predictions | None]) -> Predictions | None:
    preds = [p for p in preds if p is not None]
    if not preds:
        return None
    return Predictions(
        np.concatenate([p.index for p in preds]),
        np.concatenate([p.cat_true for p in preds]),
        np.concatenate([p.cat_pred for p in preds]),
        sum((list(p.labels_true) for p in preds), []),
        sum((list(p.labels_pred) for p in preds), []),
    )


def _versions() -> dict:
    import bishtorch

    return {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "bishtorch": getattr(bishtorch, "__version__", "0.1.0"),
        "cuda": torch.version.cuda,
        "platform": platform.platform(),
    }


def _fold_key(cfg: TrainRunCfg, fold, tasks, pre_names: dict) -> str:
    """What a finished fold's metrics depend on (a changed setting re-runs the fold)."""
    key = settings_key(cfg.trainer, cfg.model)  # RESULT_NEUTRAL fields left out
    blob = json.dumps(
        {
            "trainer": key["cfg"],
            "model": key["model"],
            "tasks": tasks,
            "transfer": {k: v for k, v in dataclasses.asdict(cfg.transfer).items() if k not in TRANSFER_NEUTRAL},
            "pre": pre_names,
            "test": np.asarray(fold.test).tolist(),
            "train": np.asarray(fold.train).tolist(),
        },
        sort_keys=True,
    )
    import hashlib

    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _summary(per_rep: list[dict]) -> dict:
    out = {}
    for k in _SUMMARY_KEYS:
        vals = [r[k] for r in per_rep if k in r and r[k] == r[k]]
        if vals:
            out[k] = {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "n": len(vals)}
    return out


def _describe(cfg: TrainRunCfg, dataset, method: str, pre_names: dict) -> dict:
    """``run.json``'s identity fields (the format of :mod:`bishtorch.eval.protocol`'s run folders)."""
    tr = cfg.trainer
    length = (f"up to {tr.epochs} epochs (early stopping: patience {tr.patience}, best-validation weights)"
              if tr.patience else f"{tr.epochs} epochs")
    notes = [f"PointNet ({cfg.model.variant}) trained {length} on {tr.num_points} points per cloud "
             f"(paper: 500 epochs; the TF release 2,048 points), Adam lr {tr.lr:g}, batch {tr.batch_size}, "
             f"model selection on {100 * tr.val_fraction:g} % of each training fold"]
    if pre_names:
        src = sorted(set(pre_names.values()))
        notes.append(f"pre-trained {cfg.transfer.epochs} epochs on {'; '.join(src)} (paper: ModelNet40)")
    if cfg.data.source == "psb":
        notes.append(f"PSB {cfg.data.name}: {len(dataset)} models of {len(dataset.categories)} categories; the "
                     "paper used 285 models of 15 unnamed categories")
    return {
        "experiment": "train", "table": "III", "name": Path(cfg.out_dir).name, "method": method,
        "dataset": {"name": cfg.data.name, "source": cfg.data.source, "categories": list(dataset.categories),
                    "num_objects": len(dataset)},
        "params": {"name": f"{tr.epochs} epochs", "epochs": tr.epochs, "num_points": tr.num_points,
                   "task": tr.task},
        "notes": notes,
        "protocol": {"folds": cfg.folds, "repetitions": cfg.repetitions,
                     "seeds": [cfg.seed + r for r in range(cfg.repetitions)]},
    }


def _cloud_records(dataset, space, test, cls: Predictions | None, seg: Predictions | None,
                   seconds: dict) -> list[dict]:
    """Per test cloud: the fields of an evaluation fold file (``bishtorch.eval.summary``).

    ``num_points`` / ``num_correct`` count the labelled points (0 / 0 without a segmenter); a cloud without a
    classifier counts as classified right (the segmenter is given the true category). ``time_s`` is the
    fold's test time per model divided by its number of clouds (a mean, not per-cloud timings).
    """
    test = [int(i) for i in np.asarray(test)]
    pred = {int(i): int(c) for i, c in zip(cls.index, cls.cat_pred, strict=True)} if cls is not None else {}
    labels = {int(i): (np.asarray(t), np.asarray(p)) for i, t, p in
              zip(seg.index, seg.labels_true, seg.labels_pred, strict=True)} if seg is not None else {}
    per_cloud = {k: v / max(len(test), 1) for k, v in seconds.items()}
    out = []
    for i in test:
        cat = dataset.object_categories[i]
        predicted = space.categories[pred[i]] if i in pred else cat
        known = labels[i][0] >= 0 if i in labels else np.zeros(0, bool)
        right = predicted == cat
        hits = int((labels[i][0][known] == labels[i][1][known]).sum()) if i in labels else 0
        out.append({"name": dataset.names[i], "category": cat, "predicted": predicted,
                    "num_points": int(known.sum()), "num_correct": hits if right else None,
                    "time_s": {**per_cloud, "total": sum(per_cloud.values())}})
    return out


def _tasks(cfg: TrainRunCfg) -> list[str]:
    return ["cls", "seg"] if cfg.trainer.task == "both" else [cfg.trainer.task]


def _load_data(cfg: TrainRunCfg, progress: bool = False):
    """The evaluated objects and their cloud source."""
    dataset = ObjectDataset.from_cfg(cfg.data, progress=progress)
    return dataset, ObjectCloudSource(dataset, name=f"{cfg.data.source}:{','.join(dataset.categories)}")


def _pretrained(cfg: TrainRunCfg, dataset, tasks: list[str]) -> tuple[dict, dict]:
    """PointNet-TL: pre-train (or reload the finished pre-training) per task; ``(inits, source names)``."""
    inits, pre_names = {}, {}
    if cfg.transfer.source != "none":
        pre_src = build_source(cfg.transfer, cfg.data, list(dataset.categories))
        for t in tasks:
            state = pretrain(pre_src, cfg.transfer, cfg.trainer, cfg.model, t, Path(cfg.out_dir) / "pretrain" / t)
            inits[t] = functools.partial(load_trunk, state=state, reinit=cfg.transfer.reinit)
            pre_names[t] = pre_src.name
    return inits, pre_names


def _fold_trainer(cfg: TrainRunCfg, source, fold, r: int, k: int, task: str, inits: dict, pre_names: dict):
    """The trainer of ``task`` on fold ``k`` of repetition ``r`` (checkpoints in ``rep<r>/fold<k>/<task>``)."""
    tcfg = dataclasses.replace(
        cfg.trainer,
        task=task,
        seed=_seed_of(cfg.trainer.seed, cfg.seed, r, k),
        checkpoint_dir=str(Path(cfg.out_dir) / f"rep{r:02d}" / f"fold{k}" / task),
    )
    return Trainer(source, fold, tcfg, cfg.model, task=task, init=inits.get(task), init_tag=pre_names.get(task, ""))


def _done_fold(fdir: Path, key: str) -> dict | None:
    """A finished fold's ``metrics.json`` entry when its key matches and its predictions exist and read; a torn
    or damaged one is named in the log and the fold is run again."""
    mfile, pfile = fdir / "metrics.json", fdir / "predictions.npz"
    if not (mfile.is_file() and pfile.is_file()):
        return None
    try:
        done = read_json(mfile)
        _load_predictions(pfile)
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile) as e:   # FileFormatError is a ValueError
        log.warning("%s: a damaged finished fold, run again (%s)", fdir, e)
        return None
    return done if isinstance(done, dict) and done.get("key") == key else None


def _worker_cfg(cfg: TrainRunCfg) -> TrainRunCfg:
    return dataclasses.replace(cfg, trainer=dataclasses.replace(cfg.trainer, progress=False), workers=1)


def _pretrain_job(cfg: TrainRunCfg, task: str) -> None:
    """Worker process: the pre-training of one task."""
    torch.set_num_threads(1)
    dataset, _ = _load_data(cfg)
    _pretrained(_worker_cfg(cfg), dataset, [task])


def _fit_job(cfg: TrainRunCfg, r: int, k: int, task: str) -> None:
    """Worker process: train (or resume) one task of one fold; the parent then tests it from its checkpoint."""
    torch.set_num_threads(1)
    cfg = _worker_cfg(cfg)
    dataset, source = _load_data(cfg)
    inits, pre_names = _pretrained(cfg, dataset, [task])
    fold = dataset.folds(cfg.folds, cfg.seed + r)[k]
    _fold_trainer(cfg, source, fold, r, k, task, inits, pre_names).fit()


def _in_workers(fn, jobs: list[tuple], workers: int, desc: str, progress: bool) -> None:
    """Run ``fn(*job)`` for every job in ``workers`` spawned processes (one torch thread each); re-raises the
    first failure."""
    import concurrent.futures as cf
    import multiprocessing as mp

    if not jobs:
        return
    with cf.ProcessPoolExecutor(min(workers, len(jobs)), mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(fn, *job) for job in jobs]
        bar = tqdm(total=len(jobs), desc=desc, unit="job", disable=not progress)
        for f in cf.as_completed(futures):
            f.result()
            bar.update()
        bar.close()


def _train_folds_in_parallel(cfg: TrainRunCfg, dataset, tasks: list[str], pre_names: dict) -> None:
    """``workers > 1``: train every unfinished (fold, task) in worker processes, so that the sequential pass of
    :func:`run` only reloads the finished checkpoints and tests them."""
    jobs = []
    for r in range(cfg.repetitions):
        for k, fold in enumerate(dataset.folds(cfg.folds, cfg.seed + r)):
            fdir = Path(cfg.out_dir) / f"rep{r:02d}" / f"fold{k}"
            if _done_fold(fdir, _fold_key(cfg, fold, tasks, pre_names)) is None:
                jobs += [(cfg, r, k, t) for t in tasks]
    jobs.sort(key=lambda j: j[3] != "seg")  # the long segmenters first
    _in_workers(_fit_job, jobs, cfg.workers, "folds", cfg.trainer.progress)


def _fold_commit(entry: dict, fold_file: Path, code: tuple) -> tuple:
    """The commit (and dirty flag) of the code that computed a fold: recorded in its metrics, else (folds of
    older runs) the one its fold file already names, else ``code`` (this run's)."""
    if "commit" in entry:
        return entry["commit"], entry.get("dirty_worktree")
    if fold_file.is_file():
        try:
            old = read_json(fold_file)
            return old["commit"], old.get("dirty_worktree")
        except (OSError, ValueError, KeyError, TypeError):
            pass
    return code


def run(cfg: TrainRunCfg) -> dict:
    """Run every repetition and fold (skipping finished folds); returns the results written to
    ``results.json``. With ``cfg.workers > 1`` the (fold, task) trainings run concurrently in worker processes
    first (CPU cores, or one GPU shared by several trainings)."""
    code = git_commit()  # the code this process runs (the checkout may move on while it trains)
    distributed = dist.is_available() and dist.is_initialized()
    rank = dist.get_rank() if distributed else 0
    if distributed and cfg.workers > 1:
        raise ValueError("workers > 1 runs folds in processes of its own: not under torchrun (use workers=1)")
    out = Path(cfg.out_dir)
    tasks = _tasks(cfg)
    dataset, source = _load_data(cfg, progress=cfg.trainer.progress and rank == 0)
    space = source.space
    if cfg.workers > 1 and cfg.transfer.source != "none":  # pre-train the tasks side by side, then reload them
        _in_workers(_pretrain_job, [(cfg, t) for t in tasks], cfg.workers, "pre-training", cfg.trainer.progress)
    inits, pre_names = _pretrained(cfg, dataset, tasks)
    if cfg.workers > 1:
        _train_folds_in_parallel(cfg, dataset, tasks, pre_names)

    method = "PointNet-TL" if inits else "PointNet"
    head = {"format": 1, **_describe(cfg, dataset, method, pre_names), "config": to_dict(cfg)}
    t_run = time.perf_counter()
    if rank == 0:
        write_json(out / "run.json", {**head, "meta": metadata(resolve_train_device(cfg.trainer.device)),
                                      "status": "running", "wall_s": None})
    results = {
        "config": to_dict(cfg),
        "versions": _versions(),
        "world_size": dist.get_world_size() if distributed else 1,
        "dataset": source.name,
        "n_objects": len(dataset),
        "categories": list(space.categories),
        "part_names": [list(p) for p in space.part_names],
        "method": method,
        "pretrain_source": pre_names or None,
        "folds": [],
        "repetitions": [],
    }
    device = None
    for r in range(cfg.repetitions):
        fold_seed = cfg.seed + r
        rep_cls, rep_seg = [], []
        for k, fold in enumerate(dataset.folds(cfg.folds, fold_seed)):
            fdir = out / f"rep{r:02d}" / f"fold{k}"
            key = _fold_key(cfg, fold, tasks, pre_names)
            mfile = fdir / "metrics.json"
            done = _done_fold(fdir, key)
            if done is not None:
                cls_p, seg_p = _load_predictions(fdir / "predictions.npz")
                entry = done
                log.info("rep %d fold %d: already done", r, k)
            else:
                preds, fits, seconds = {}, {}, {}
                for t in tasks:
                    trainer = _fold_trainer(cfg, source, fold, r, k, t, inits, pre_names)
                    device = str(trainer.device)
                    fit = trainer.fit()
                    fits[t] = {
                        "best_epoch": fit.best_epoch,
                        "best_val_acc": fit.best_val_acc,
                        "epochs": fit.epochs_run,
                        "n_fit": int(len(trainer.fit_idx)),
                        "n_val": int(len(trainer.val_idx)),
                        "global_batch": trainer.global_batch,
                    }
                    t0 = time.perf_counter()
                    preds[t] = trainer.predict(fold.test)
                    seconds["classify" if t == "cls" else "segment"] = time.perf_counter() - t0
                cls_p, seg_p = preds.get("cls"), preds.get("seg")
                entry = {
                    "key": key,
                    "repetition": r,
                    "fold": k,
                    "fold_seed": fold_seed,
                    "trainer_seed": trainer.cfg.seed,  # the same for both tasks of the fold
                    "n_train": int(len(fold.train)),
                    "n_test": int(len(fold.test)),
                    "train": fits,
                    "metrics": fold_metrics(space, cls_p, seg_p),
                    "device": device,
                    "test_s": seconds,
                }
                entry["commit"], entry["dirty_worktree"] = code  # the code that trained and tested it
                if rank == 0:
                    _save_predictions(fdir / "predictions.npz", cls_p, seg_p)
                    _write_json(mfile, entry)
            device = device or entry.get("device")
            if rank == 0:
                ffile = out / "folds" / f"r{r:02d}_f{k}.json"
                commit, dirty = _fold_commit(entry, ffile, code)
                write_json(ffile, {
                    "rep": r, "seed": fold_seed, "fold": k, "commit": commit, "dirty_worktree": dirty,
                    "test": [dataset.names[i] for i in np.asarray(fold.test)],
                    "clouds": _cloud_records(dataset, space, fold.test, cls_p, seg_p, entry.get("test_s", {})),
                    "error": None})
            rep_cls.append(cls_p)
            rep_seg.append(seg_p)
            results["folds"].append(entry)
            if rank == 0:
                _write_json(out / "results.json", results)
        rep = fold_metrics(space, _concat(rep_cls), _concat(rep_seg))  # pooled over the k test folds
        results["repetitions"].append({"repetition": r, "fold_seed": fold_seed, **rep})
        results["summary"] = _summary(results["repetitions"])
        if rank == 0:
            _write_json(out / "results.json", results)
    results["device"] = device
    if rank == 0:
        _write_json(out / "results.json", results)
        png = cfg.trainer.plot and plot_run_curves(
            out, title=f"{method} on {cfg.data.name}: training loss and validation accuracy")
        if png:
            write_bytes(out / "curves.png", png)
        write_summary(out)
        write_json(out / "run.json", {**head, "meta": metadata(device or "cpu"), "status": "complete",
                                      "wall_s": time.perf_counter() - t_run})
    if distributed:
        dist.barrier()
    return results


def _init_distributed() -> bool:
    """Start the process group when launched by torchrun (``WORLD_SIZE`` > 1)."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1 or dist.is_initialized():
        return False
    backend = "nccl" if torch.cuda.is_available() else "gloo"
    if backend == "nccl":
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    dist.init_process_group(backend)
    return True


def main(argv: list[str] | None = None) -> int:
    """``bishtorch train [key=value ...]``; returns the exit status."""
    from bishtorch.cli.common import debug, fail, is_input_error
    from bishtorch.cli.hydra_compose import compose
    from bishtorch.config.convert import build

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(__doc__)
        print(
            "examples:\n  bishtorch train trainer=tiny model=tiny repetitions=1 out_dir=outputs/tiny\n"
            "  bishtorch train data=psb transfer.source=procedural out_dir=outputs/table3_psb_tl"
        )
        return 0
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    from bishtorch.memory import retain_freed_memory

    retain_freed_memory(all_blocks=True)  # a training step frees and allocates gigabytes: keep them
    try:
        cfg = build(TrainRunCfg, compose("train", argv))
    except Exception as e:  # noqa: BLE001 - a bad override or setting: one line, exit code 2
        if debug() or not is_input_error(e):
            raise
        return fail("bishtorch train", e)
    started = _init_distributed()
    rank = dist.get_rank() if dist.is_initialized() else 0
    try:
        res = run(cfg)
    finally:
        if started:
            dist.destroy_process_group()
    if rank == 0:
        summ = res.get("summary", {})
        print(json.dumps({"out_dir": cfg.out_dir, "method": res["method"], "summary": summ}, indent=1))
    return 0
