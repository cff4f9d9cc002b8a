"""PointNet-TL: pre-train on a large source set, then fine-tune on each fold (trunk kept, heads re-made).

The paper pre-trains on ModelNet40. Sources, in order of preference:

- ``"modelnet40"``: the standard HDF5 release (``modelnet40_ply_hdf5_2048/ply_data_train*.h5``, keys ``data``
  ``[M, 2048, 3]`` and ``label`` ``[M, 1]``; needs the ``h5py`` package). ModelNet40 is y-up; the clouds are
  rotated to our z-up convention (``(x, y, z) -> (x, -z, y)``) when loaded.
- ``"procedural"`` (substitute, no download): many procedural objects generated with other seeds (``data seed
  + seed_offset``, default offset 10,000) so no test object is seen in pre-training.
- ``"psb"`` (substitute): PSB categories disjoint from the evaluated ones (checked).

Pre-training is done once per run (it sees no object of the evaluated dataset, so every fold and repetition
may share it) and cached under the run folder; the classifier is pre-trained as in TF ``train.py``; a
segmenter's encoder is pre-trained as a classifier with the part-segmentation trunk and the TF auxiliary head
(``PointNetCls(trunk="seg")``), because ModelNet40 has no part labels. Fine-tuning copies the ``encoder.*``
weights (T-Nets and shared MLPs) and leaves the fully connected / segmentation heads freshly initialised.
"""

import dataclasses
import logging
from pathlib import Path

import numpy as np
from torch import nn

from baselines.pointnet.config import TrainCfg, TransferCfg
from baselines.pointnet.data import ArrayCloudSource, ObjectCloudSource
from baselines.pointnet.model import PointNetCfg
from baselines.pointnet.trainer import Trainer
from bishtorch.data.dataset import DataCfg, Fold, ObjectDataset

log = logging.getLogger(__name__)

__all__ = ["load_modelnet40", "build_source", "pretrain", "load_trunk"]


def load_modelnet40(path: str | Path, split: str = "train") -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Read the ModelNet40 HDF5 release.

    Args:
        path: folder with ``ply_data_{split}*.h5`` (and optionally ``shape_names.txt``).
        split: ``"train"`` or ``"test"``.

    Returns:
        points ``[M, 2048, 3]`` float32 (rotated to z-up), labels ``[M]`` int64, the 40 class names.

    Raises:
        ImportError: ``h5py`` is not installed.
        FileNotFoundError: no matching file.
    """
    try:
        import h5py
    except ImportError as e:
        raise ImportError(
            "reading ModelNet40 (modelnet40_ply_hdf5_2048/*.h5) needs the 'h5py' package, which is "
            "not installed: pip install h5py, or use transfer.source=procedural"
        ) from e
    root = Path(path)
    files = sorted(root.glob(f"ply_data_{split}*.h5")) or sorted(root.glob(f"*{split}*.h5"))
    if not files:
        raise FileNotFoundError(f"no ModelNet40 {split} .h5 files under {root}")
    pts, lab = [], []
    for f in files:
        with h5py.File(f, "r") as h:
            pts.append(np.asarray(h["data"], np.float32))
            lab.append(np.asarray(h["label"], np.int64).ravel())
    points = np.concatenate(pts)
    points = np.stack([points[..., 0], -points[..., 2], points[..., 1]], -1)  # y-up -> z-up
    labels = np.concatenate(lab)
    names_file = root / "shape_names.txt"
    names = names_file.read_text().split() if names_file.is_file() else [f"class_{i}" for i in range(40)]
    return points, labels, names


def source_data(cfg: TransferCfg, data: DataCfg, evaluated_categories: list[str] | None = None) -> DataCfg:
    """The data settings of a ``"procedural"`` or ``"psb"`` pre-training source (``cfg.packed``: its packed
    clouds, if any).

    Raises:
        ValueError: ``"psb"`` without categories, or categories that overlap ``evaluated_categories``.
    """
    if cfg.source == "procedural":
        return dataclasses.replace(data, source="procedural", categories=cfg.categories,
                                   per_category=cfg.per_category, seed=data.seed + cfg.seed_offset, packed=cfg.packed)
    if cfg.source == "psb":
        if not cfg.categories:
            raise ValueError("transfer.source=psb needs transfer.categories (disjoint from the evaluated ones)")
        overlap = {c.lower() for c in cfg.categories} & {c.lower() for c in evaluated_categories or []}
        if overlap:
            raise ValueError(f"transfer.categories overlap the evaluated categories: {sorted(overlap)}")
        return dataclasses.replace(data, source="psb", categories=list(cfg.categories),
                                   psb_root=cfg.psb_root or data.psb_root, packed=cfg.packed)
    raise ValueError(f"transfer.source {cfg.source!r} has no source set")


def build_source(cfg: TransferCfg, data: DataCfg, evaluated_categories: list[str]):
    """The pre-training source as a cloud source with a ``name`` recorded in results."""
    if cfg.source == "modelnet40":
        if not cfg.modelnet40_path:
            raise ValueError("transfer.source=modelnet40 needs transfer.modelnet40_path")
        pts, lab, names = load_modelnet40(cfg.modelnet40_path)
        return ArrayCloudSource(pts, lab, names, name=f"modelnet40:{cfg.modelnet40_path}")
    src = source_data(cfg, data, evaluated_categories)
    ds = ObjectDataset.from_cfg(src)
    cats = ",".join(ds.categories)
    if cfg.source == "procedural":
        return ObjectCloudSource(ds, name=f"procedural:seed={src.seed},per_category={cfg.per_category},"
                                          f"categories={cats}")
    return ObjectCloudSource(ds, name=f"psb:categories={cats}")


def pretrain(
    source,
    cfg: TransferCfg,
    train_cfg: TrainCfg,
    model_cfg: PointNetCfg,
    task: str,
    out_dir: str | Path | None,
) -> dict:
    """Pre-train a classifier (``task="cls"``) or a segmenter's encoder (``task="seg"``) on all of ``source``.

    Args:
        source: cloud source from :func:`build_source`.
        cfg: transfer settings (epochs, validation share).
        train_cfg: the run's training settings (batch, points, lr schedule, device, ...).
        model_cfg: architecture (same as fine-tuning).
        task: the task that will be fine-tuned.
        out_dir: checkpoint folder (resumed / reused when already trained).

    Returns:
        the pre-trained state dict (on CPU).
    """
    fold = Fold(np.arange(len(source)), np.zeros(0, np.int64))
    tcfg = dataclasses.replace(
        train_cfg,
        task="cls",
        epochs=cfg.epochs,
        val_fraction=cfg.val_fraction,
        checkpoint_dir=None if out_dir is None else str(out_dir),
    )
    trainer = Trainer(source, fold, tcfg, model_cfg, task="cls", trunk="seg" if task == "seg" else "cls")
    res = trainer.fit()
    log.info(
        "pre-trained %s on %s: epoch %d, val acc %.1f",
        task,
        getattr(source, "name", "?"),
        res.best_epoch,
        res.best_val_acc,
    )
    return {k: v.detach().cpu() for k, v in trainer.net.state_dict().items()}


def load_trunk(model: nn.Module, state: dict, reinit: str = "head") -> int:
    """Copy pre-trained weights into ``model``.

    Args:
        model: the freshly built fine-tuning model.
        state: pre-trained state dict.
        reinit: ``"head"``: only ``encoder.*`` tensors; ``"none"``: every tensor whose name and shape match.

    Returns:
        number of tensors copied.

    Raises:
        ValueError: an encoder tensor is missing or has another shape (``"head"``), or nothing matched
            (``"none"``).
    """
    own = model.state_dict()
    if reinit == "head":
        want = [k for k in own if k.startswith("encoder.")]
        bad = [k for k in want if k not in state or state[k].shape != own[k].shape]
        if bad:
            raise ValueError(
                f"no pre-trained tensor for {len(bad)} encoder tensors (different trunk or width?), "
                f"e.g. {bad[:3]}"
            )
        take = {k: state[k] for k in want}
    else:
        take = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
        if not take:
            raise ValueError("no pre-trained tensor matches the model (different trunk or width?)")
    own.update({k: v.to(own[k].device, own[k].dtype) for k, v in take.items()})
    model.load_state_dict(own)
    return len(take)
