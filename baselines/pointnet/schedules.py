"""The TF release's schedules in *sample* units (TF counts ``global_step · batch_size``).

- learning rate ``max(lr_min, lr · rate^floor(samples / decay_step))`` (Adam, staircase);
- BN momentum ``max(0.01, 0.5 · 0.5^floor(samples / bn_decay_step))`` (TF ``bn_decay = 1 - momentum``, clipped
  at 0.99).

TF's decay steps are absolute (200,000 samples ≈ 20 epochs of ModelNet40; part seg 16,881·20 samples, BN step
doubled). On our small folds an absolute step would never be reached in 500 epochs, so by default the steps
are ``lr_decay_epochs`` / ``bn_decay_epochs`` epochs of the fitted set (``samples_per_epoch = steps · batch``;
the last partial batch is dropped, as TF does); ``lr_decay_step_samples`` sets TF's absolute value instead.
"""

from baselines.pointnet.config import TrainCfg
from baselines.pointnet.model import staircase

__all__ = ["lr_at", "bn_momentum_at"]

#: TF defaults per task: (lr decay rate, BN decay step in lr-decay steps).
_TF_LR_RATE = {"cls": 0.7, "seg": 0.5}
_TF_BN_EPOCHS = {"cls": 20.0, "seg": 40.0}


def _decay_steps(cfg: TrainCfg, task: str, samples_per_epoch: int) -> tuple[float, float]:
    bn_epochs = cfg.bn_decay_epochs if cfg.bn_decay_epochs is not None else _TF_BN_EPOCHS[task]
    if cfg.lr_decay_step_samples is not None:
        lr_step = float(cfg.lr_decay_step_samples)
        return lr_step, lr_step * bn_epochs / cfg.lr_decay_epochs
    return cfg.lr_decay_epochs * samples_per_epoch, bn_epochs * samples_per_epoch


def lr_at(cfg: TrainCfg, task: str, samples: int, samples_per_epoch: int) -> float:
    """Learning rate after ``samples`` training samples (TF staircase exponential decay with floor)."""
    rate = cfg.lr_decay_rate if cfg.lr_decay_rate is not None else _TF_LR_RATE[task]
    step, _ = _decay_steps(cfg, task, samples_per_epoch)
    return staircase(cfg.lr, rate, step, samples, floor=cfg.lr_min)


def bn_momentum_at(cfg: TrainCfg, task: str, samples: int, samples_per_epoch: int) -> float:
    """PyTorch BN momentum after ``samples`` samples: ``max(min, init · rate^floor(samples / step))``."""
    _, step = _decay_steps(cfg, task, samples_per_epoch)
    return staircase(cfg.bn_momentum_init, cfg.bn_momentum_rate, step, samples, floor=cfg.bn_momentum_min)
