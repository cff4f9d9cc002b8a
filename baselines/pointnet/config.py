"""Settings of the PointNet baselines: training (:class:`TrainCfg`), pre-training (:class:`TransferCfg`) and a
whole ``bishtorch train`` run (:class:`TrainRunCfg`, what ``configs/train.yaml`` is converted into), and which of
them leave results unchanged (one source for checkpoint fingerprints and finished-fold keys)."""

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from baselines.pointnet.model import PointNetCfg
from bishtorch.checks import check_at_least, check_positive, check_setting
from bishtorch.data.dataset import DataCfg
from bishtorch.device import check_device_name

__all__ = ["TrainCfg", "TransferCfg", "TrainRunCfg", "RESULT_NEUTRAL", "TRAJECTORY_NEUTRAL", "TRANSFER_NEUTRAL",
           "settings_key"]


@dataclass
class TrainCfg:
    """Training settings (defaults: the paper's Table III protocol on the TF recipe).

    Attributes:
        task: ``"cls"``, ``"seg"`` or ``"both"`` (the entry point trains a classifier and a segmenter per
            fold).
        epochs: training epochs (paper 500).
        batch_size: global batch (TF 32); divided among DDP ranks.
        lr: initial Adam learning rate (paper 0.001).
        lr_decay_rate: staircase factor (``None``: TF, 0.7 for cls, 0.5 for seg).
        lr_decay_epochs: decay step in epochs of the fitted set.
        lr_decay_step_samples: absolute decay step in samples (TF 200000 cls); overrides ``lr_decay_epochs``.
        lr_min: learning-rate floor (TF 1e-5).
        bn_momentum_init, bn_momentum_rate, bn_momentum_min: TF 0.5, 0.5, 0.01 (PyTorch momentum).
        bn_decay_epochs: BN step in epochs (``None``: TF, 20 for cls and 40 for seg); with
            ``lr_decay_step_samples`` the BN step is that value times ``bn_decay_epochs / lr_decay_epochs``.
        weight_decay: Adam L2 (TF 0).
        num_points: points per training sample (resampled, seeded).
        augment: ``"tf"`` (cls: rotation about the up axis + jitter; seg: none, as TF), ``"none"``,
            ``"rotate_jitter"`` (both tasks).
        jitter_sigma, jitter_clip: TF 0.01, 0.05.
        seg_weight: segmentation loss weight; ``1 - seg_weight`` goes to the auxiliary classifier (TF 1.0).
        val_fraction: share of the training fold held out for model selection (0 = select the last epoch).
        seed: seeds model init, data order, resampling, augmentation and dropout.
        device: ``"cpu"``, ``"cuda"``, ``"cuda:1"`` or ``"auto"``; under torchrun CUDA ranks use
            ``LOCAL_RANK``.
        amp: float16 autocast + grad scaling (CUDA only; ignored on CPU).
        checkpoint_dir: folder for ``last.pt``, ``best.pt``, ``log.csv``, ``curves.png`` (``None``: no files,
            no resume).
        eval_points: segmentation test clouds: ``None`` = every point of the cloud (TF ``part_seg/test.py``);
            an int resamples that many and propagates labels to all points by nearest neighbour.
        eval_batch_size: batch of the validation and classification test passes.
        num_workers: DataLoader workers.
        progress: tqdm progress bars (rank 0).
        plot: draw ``curves.png`` (matplotlib).
        plot_every: redraw it every this many epochs (0: only at the end).
        sync_bn: SyncBatchNorm under DDP on CUDA.
        patience: early stopping: stop after this many epochs without a better validation score (``None``: run
            every epoch). Needs a validation split.
        checkpoint_every: write ``last.pt`` every this many epochs (and always at the last one); more than 1
            when epochs are short (GPU), since a segmenter's checkpoint is ~100 MB.
    """

    task: Literal["cls", "seg", "both"] = "both"
    epochs: int = 500
    batch_size: int = 32
    lr: float = 0.001
    lr_decay_rate: float | None = None
    lr_decay_epochs: float = 20.0
    lr_decay_step_samples: int | None = None
    lr_min: float = 1e-5
    bn_momentum_init: float = 0.5
    bn_momentum_rate: float = 0.5
    bn_momentum_min: float = 0.01
    bn_decay_epochs: float | None = None
    weight_decay: float = 0.0
    num_points: int = 2048
    augment: Literal["tf", "none", "rotate_jitter"] = "tf"
    jitter_sigma: float = 0.01
    jitter_clip: float = 0.05
    seg_weight: float = 1.0
    val_fraction: float = 0.1
    seed: int = 0
    device: str = "auto"
    amp: bool = True
    checkpoint_dir: str | None = None
    eval_points: int | None = None
    eval_batch_size: int = 32
    num_workers: int = 0
    progress: bool = True
    plot: bool = True
    plot_every: int = 10
    sync_bn: bool = True
    patience: int | None = None
    checkpoint_every: int = 1

    def __post_init__(self):
        check_at_least(self, 1, "batch_size", "num_points", "eval_batch_size", "eval_points", "checkpoint_every",
                       "patience")
        check_at_least(self, 0, "epochs", "num_workers", "plot_every", "lr_min", "weight_decay")   # 0: the init
        check_positive(self, "lr", "lr_decay_epochs", "lr_decay_rate", "lr_decay_step_samples")
        check_setting("val_fraction", self.val_fraction, 0 <= self.val_fraction < 1, "a number in [0, 1)")
        check_device_name(self.device)


#: Settings that change neither how a model trains nor its test results (only speed, files, display).
RESULT_NEUTRAL = frozenset(
    {
        "progress",
        "device",
        "num_workers",
        "plot",
        "plot_every",
        "checkpoint_dir",
        "checkpoint_every",
        "eval_batch_size",
        "amp",
    }
)
#: ... plus those that change when training stops or how the test is run, not a checkpoint's trajectory (a
#: checkpoint resumes across them; a finished fold is re-evaluated when they change).
TRAJECTORY_NEUTRAL = RESULT_NEUTRAL | {"epochs", "patience", "eval_points"}
#: Pre-training settings that only say where the same clouds are read from (a packed copy of them).
TRANSFER_NEUTRAL = frozenset({"packed"})
#: Architecture settings that change speed only (``layout``: both layouts share parameters and results).
_MODEL_NEUTRAL = frozenset({"layout", "fused"})


def settings_key(cfg: "TrainCfg", model_cfg: PointNetCfg, skip: frozenset = RESULT_NEUTRAL) -> dict:
    """The training and model settings that matter, as plain dicts (for fingerprints and fold keys)."""
    return {
        "cfg": {k: v for k, v in dataclasses.asdict(cfg).items() if k not in skip},
        "model": {k: v for k, v in dataclasses.asdict(model_cfg).items() if k not in _MODEL_NEUTRAL},
    }


@dataclass
class TransferCfg:
    """Transfer-learning settings.

    Attributes:
        source: ``"none"`` (plain PointNet), ``"modelnet40"``, ``"procedural"`` or ``"psb"``.
        modelnet40_path: folder holding the ``ply_data_train*.h5`` files (``modelnet40`` only).
        per_category: procedural objects per category (hundreds for a real run).
        seed_offset: procedural source seed = evaluated data seed + this.
        categories: source categories (procedural: default all four; psb: required, disjoint from the data).
        psb_root: PSB location for ``"psb"`` (``None``: the default).
        epochs: pre-training epochs (TF ModelNet40 default 250).
        val_fraction: share of the source held out for pre-training model selection.
        reinit: ``"head"`` (copy the encoder only) or ``"none"`` (copy every tensor whose shape matches).
        packed: ``"procedural"`` or ``"psb"``: a packed-clouds file of the source to read instead of its meshes
            (:mod:`bishtorch.data.packed`; where the PSB or trimesh cannot go).
    """

    source: Literal["none", "modelnet40", "procedural", "psb"] = "none"
    modelnet40_path: str | None = None
    per_category: int = 200
    seed_offset: int = 10_000
    categories: list[str] | None = None
    psb_root: str | None = None
    epochs: int = 250
    val_fraction: float = 0.05
    reinit: Literal["head", "none"] = "head"
    packed: str | None = None


@dataclass
class TrainRunCfg:
    """``bishtorch train``: PointNet / PointNet-TL over repeated k-fold cross-validation (paper Table III).

    Attributes:
        data: the evaluated objects (the same folds as BiSH-PA: ``ObjectDataset.folds(folds, seed + r)``).
        model: architecture.
        trainer: training settings (``trainer.task``: ``cls``, ``seg`` or ``both``).
        transfer: pre-training source (``transfer.source=none``: plain PointNet).
        folds: k of the k-fold cross-validation (paper 4).
        repetitions: repetitions of the cross-validation (paper 10), fold seeds ``seed .. seed + repetitions
            - 1``.
        seed: first fold seed; also mixed into every trainer seed.
        out_dir: results folder (``results.json``, ``rep<r>/fold<k>/...``); finished folds are not run again.
        workers: (fold, task) trainings run at once, each in a process of its own with one torch thread (CPU
            cores; on a GPU, several small trainings share the device). 1: one after the other in this process.
    """

    data: DataCfg = field(default_factory=DataCfg)
    model: PointNetCfg = field(default_factory=PointNetCfg)
    trainer: TrainCfg = field(default_factory=TrainCfg)
    transfer: TransferCfg = field(default_factory=TransferCfg)
    folds: int = 4
    repetitions: int = 10
    seed: int = 0
    out_dir: str = "outputs/train"
    workers: int = 1

    def __post_init__(self):
        check_at_least(self, 1, "workers", "repetitions")
        check_at_least(self, 2, "folds")
