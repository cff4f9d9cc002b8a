"""Top-level settings of ``bishtorch train`` (what ``configs/train.yaml`` is converted into)."""

from dataclasses import dataclass, field

from baselines.pointnet.model import PointNetCfg
from baselines.pointnet.trainer import TrainCfg
from baselines.pointnet.transfer import TransferCfg
from bishtorch.data.dataset import DataCfg

__all__ = ["TrainRunCfg"]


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
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
