"""One PointNet trainer for classification and part segmentation on the shared folds.

The TF schedules are in :mod:`baselines.pointnet.schedules`, the settings in :mod:`baselines.pointnet.config`.

Model selection uses a held-out validation split of the training fold (never the test fold); with ``patience``
training stops once the validation score has not improved for that many epochs (early stopping), and the
best-validation weights are restored for the test either way. Every ``checkpoint_every`` epochs (and at the
last one) an atomic checkpoint is written; a run started again with the same settings resumes from it and gives the same
result as an uninterrupted run (data order, resampling, augmentation and dropout are seeded per epoch). Under
``torch.distributed`` (``torchrun``) the model is wrapped in DDP, each rank reads its share of every global
batch (``DistributedSampler``; ``batch_size`` is the *global* batch) and only rank 0 writes files.
"""

import csv
import dataclasses
import hashlib
import io
import json
import logging
import math
import os
import time
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import Tensor, nn
from torch.utils.data import DataLoader
from torch.utils.data.distributed import DistributedSampler
from tqdm.auto import tqdm

from baselines.pointnet.config import TRAJECTORY_NEUTRAL, TrainCfg, settings_key
from baselines.pointnet.curves import plot_curves
from baselines.pointnet.data import CloudSource, ObjectCloudSource, PartSpace, PointNetDataset
from baselines.pointnet.evaluation import Predictions, restricted_argmax
from baselines.pointnet.model import PointNetCfg, build_model, feature_transform_regularizer, set_bn_momentum
from baselines.pointnet.schedules import bn_momentum_at, lr_at
from bishtorch.provenance import write_bytes

log = logging.getLogger(__name__)

__all__ = ["Trainer", "FitResult", "atomic_torch_save", "resolve_train_device"]

class FitResult(NamedTuple):
    """Outcome of :meth:`Trainer.fit`: selected epoch (1-based), its validation accuracy, the per-epoch
    log."""

    best_epoch: int
    best_val_acc: float
    epochs_run: int
    rows: list


def _dist_info() -> tuple[bool, int, int]:
    if dist.is_available() and dist.is_initialized():
        return True, dist.get_rank(), dist.get_world_size()
    return False, 0, 1


def resolve_train_device(name: str) -> torch.device:
    """``auto`` / ``cuda`` / ``cpu``; under torchrun a bare ``cuda`` means ``cuda:$LOCAL_RANK``."""
    from bishtorch.device import resolve_device

    dev = resolve_device(name)
    if dev.type == "cuda" and dev.index is None and "LOCAL_RANK" in os.environ:
        dev = torch.device("cuda", int(os.environ["LOCAL_RANK"]))
    return dev


def _seed_of(*parts) -> int:
    words = [zlib.crc32(p.encode()) if isinstance(p, str) else int(p) & 0xFFFFFFFF for p in parts]
    return int(np.random.SeedSequence(words).generate_state(1, np.uint32)[0])


def atomic_torch_save(obj, path: Path) -> None:
    """``torch.save`` to a temporary file in the same folder, then rename (never a half-written file)."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    write_bytes(Path(path), buf.getvalue())


class Trainer:
    """Train one PointNet (classifier or segmenter) on the training part of a fold.

    Args:
        source: the clouds (an :class:`~bishtorch.data.dataset.ObjectDataset` is wrapped automatically).
        fold: a :class:`~bishtorch.data.dataset.Fold`: training / test indices into ``source``.
        cfg: training settings.
        model_cfg: architecture settings.
        task: ``"cls"`` or ``"seg"`` (default: ``cfg.task``).
        init: called on the freshly built model before training (transfer learning); ``init_tag`` names it in
            the checkpoint fingerprint.
        trunk: classifier trunk (``"seg"``: pre-train a segmenter's encoder, see :class:`PointNetCls`).
    """

    def __init__(
        self,
        source,
        fold,
        cfg: TrainCfg,
        model_cfg: PointNetCfg | None = None,
        task: str | None = None,
        init: Callable[[nn.Module], None] | None = None,
        init_tag: str = "",
        trunk: str = "cls",
    ):
        if not hasattr(source, "get"):
            source = ObjectCloudSource(source)
        self.source: CloudSource = source
        self.space: PartSpace = source.space
        model_cfg = model_cfg or PointNetCfg()
        self.cfg, self.model_cfg = cfg, model_cfg
        self.task = task or cfg.task
        if self.task not in ("cls", "seg"):
            raise ValueError(f"Trainer trains 'cls' or 'seg', got task={self.task!r}")
        if cfg.patience is not None and (cfg.patience < 1 or cfg.val_fraction <= 0):
            raise ValueError(
                f"trainer.patience={cfg.patience}: early stopping needs patience >= 1 and a validation split "
                f"(val_fraction > 0, got {cfg.val_fraction})"
            )
        if cfg.checkpoint_every < 1:
            raise ValueError(f"trainer.checkpoint_every must be >= 1, got {cfg.checkpoint_every}")
        self.fold = fold
        self.distributed, self.rank, self.world = _dist_info()
        self.device = resolve_train_device(cfg.device)
        self.use_amp = bool(cfg.amp) and self.device.type == "cuda"
        self.init_tag = init_tag
        cats = source.category_ids()
        if cfg.val_fraction > 0:
            from bishtorch.data.dataset import validation_split  # lazy: sklearn is slow to import

            self.fit_idx, self.val_idx = validation_split(
                np.asarray(fold.train), list(cats), cfg.val_fraction, seed=cfg.seed
            )
        else:
            self.fit_idx, self.val_idx = np.sort(np.asarray(fold.train)), np.zeros(0, np.int64)

        torch.manual_seed(_seed_of(cfg.seed, "init"))
        self.trunk = trunk
        self.net = build_model(
            self.task, model_cfg, self.space.num_categories, max(1, self.space.num_parts), trunk
        ).to(self.device)
        if init is not None:
            init(self.net)
        self.part_mask = self.space.mask(self.device) if self.space.num_parts else None
        if self.distributed:
            if self.device.type == "cuda" and cfg.sync_bn:
                self.net = nn.SyncBatchNorm.convert_sync_batchnorm(self.net)
            ids = [self.device.index] if self.device.type == "cuda" else None
            # the segmenter's auxiliary classifier gets no gradient when seg_weight = 1 (TF)
            self.model: nn.Module = nn.parallel.DistributedDataParallel(
                self.net, device_ids=ids, find_unused_parameters=self.task == "seg"
            )
        else:
            self.model = self.net
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.scaler = torch.amp.GradScaler(self.device.type, enabled=self.use_amp)

        augment = cfg.augment == "rotate_jitter" or (cfg.augment == "tf" and self.task == "cls")
        self.train_set = PointNetDataset(
            source,
            self.fit_idx,
            cfg.num_points,
            _seed_of(cfg.seed, "train"),
            augment=augment,
            jitter_sigma=cfg.jitter_sigma,
            jitter_clip=cfg.jitter_clip,
            up_axis=getattr(source, "up_axis", 2),
        )
        if cfg.batch_size % self.world:
            raise ValueError(f"batch_size {cfg.batch_size} is not divisible by the world size {self.world}")
        global_batch = cfg.batch_size
        if model_cfg.batch_norm and len(self.fit_idx) // self.world < 2:
            raise ValueError(
                f"{len(self.fit_idx)} training clouds after the validation split: BatchNorm needs "
                f"at least 2 per rank (lower val_fraction or use more objects)"
            )
        if len(self.fit_idx) < global_batch:  # tiny sets: one batch per epoch rather than none
            global_batch = max(self.world, len(self.fit_idx) // self.world * self.world)
            log.warning(
                "only %d training clouds: global batch %d instead of %d",
                len(self.fit_idx),
                global_batch,
                cfg.batch_size,
            )
        self.local_batch = global_batch // self.world
        self.global_batch = self.local_batch * self.world
        self.sampler = DistributedSampler(
            self.train_set,
            num_replicas=self.world,
            rank=self.rank,
            shuffle=True,
            seed=_seed_of(cfg.seed, "order"),
            drop_last=True,
        )
        self.steps_per_epoch = len(self.sampler) // self.local_batch
        self.samples_per_epoch = self.steps_per_epoch * self.global_batch
        self.ckpt_dir = Path(cfg.checkpoint_dir) if cfg.checkpoint_dir else None

    # ------------------------------------------------------------------ loss / steps

    def loss(self, batch: dict) -> tuple[Tensor, Tensor, Tensor]:
        """Loss of one (local) batch; returns (loss, correct count, count) for the running accuracy."""
        pts, cat, lab = batch["points"], batch["category"], batch["labels"]
        out = self.model(pts, cat)
        if self.task == "cls":
            loss = F.cross_entropy(out.logits.float(), cat)
            hits, count = (out.logits.argmax(-1) == cat).sum(), torch.tensor(cat.numel(), device=cat.device)
        else:
            per_pt = F.cross_entropy(out.logits.float().transpose(1, 2), lab.clamp_min(0), reduction="none")
            valid = lab >= 0
            n = valid.sum(1)
            per_obj = (per_pt * valid).sum(1) / n.clamp_min(1)  # TF: mean over points, then over clouds
            has = n > 0  # mean over the clouds with labelled points (0 when none; no data-dependent branch)
            seg = (per_obj * has).sum() / has.sum().clamp_min(1)
            loss = self.cfg.seg_weight * seg
            if self.cfg.seg_weight < 1:
                loss = loss + (1 - self.cfg.seg_weight) * F.cross_entropy(out.cls_logits.float(), cat)
            hits, count = ((out.logits.argmax(-1) == lab) & valid).sum(), valid.sum()
        if out.feature_transform is not None and self.model_cfg.reg_weight > 0:
            reg = feature_transform_regularizer(out.feature_transform, self.model_cfg.variant)
            if self.model_cfg.variant == "faithful":
                reg = reg * self.world  # a batch *sum*: DDP averages gradients, so scale to the global sum
            loss = loss + self.model_cfg.reg_weight * reg
        return loss, hits, count

    def _to(self, batch: dict) -> dict:
        return {k: v.to(self.device, non_blocking=True) for k, v in batch.items()}

    def _train_epoch(self, epoch: int, step0: int) -> tuple[float, float, int]:
        self.model.train()
        self.sampler.set_epoch(epoch)
        self.train_set.set_epoch(epoch)
        torch.manual_seed(_seed_of(self.cfg.seed, "dropout", epoch, self.rank))
        loader = DataLoader(
            self.train_set,
            batch_size=self.local_batch,
            sampler=self.sampler,
            drop_last=True,
            num_workers=self.cfg.num_workers,
            pin_memory=self.device.type == "cuda",
        )
        tot_loss = torch.zeros((), device=self.device)
        hits = torch.zeros((), device=self.device, dtype=torch.long)
        count = torch.zeros((), device=self.device, dtype=torch.long)
        step = step0
        for batch in loader:
            samples = step * self.global_batch
            for g in self.opt.param_groups:
                g["lr"] = lr_at(self.cfg, self.task, samples, self.samples_per_epoch)
            set_bn_momentum(self.net, bn_momentum_at(self.cfg, self.task, samples, self.samples_per_epoch))
            batch = self._to(batch)
            self.opt.zero_grad(set_to_none=True)
            with torch.autocast(self.device.type, dtype=torch.float16, enabled=self.use_amp):
                loss, h, c = self.loss(batch)
            self.scaler.scale(loss).backward()
            self.scaler.step(self.opt)
            self.scaler.update()
            tot_loss += loss.detach()
            hits += h
            count += c
            step += 1
        if self.distributed:
            stats = torch.stack([tot_loss.double(), hits.double(), count.double()])
            dist.all_reduce(stats)
            tot_loss, hits, count = stats[0] / self.world, stats[1], stats[2]
        n = max(1, step - step0)
        return float(tot_loss) / n, 100.0 * float(hits) / max(1.0, float(count)), step

    # ------------------------------------------------------------------ evaluation

    @torch.no_grad()
    def _validate(self) -> tuple[float, float]:
        """(loss, accuracy %) on the validation split (every rank computes it: no communication needed)."""
        if len(self.val_idx) == 0:
            return float("nan"), float("nan")
        self.net.eval()
        ds = PointNetDataset(self.source, self.val_idx, self.cfg.num_points, _seed_of(self.cfg.seed, "val"))
        loader = DataLoader(ds, batch_size=self.cfg.eval_batch_size, num_workers=self.cfg.num_workers)
        tot, hits, count, nb = 0.0, 0, 0, 0
        for batch in loader:
            b = self._to(batch)
            with torch.autocast(self.device.type, dtype=torch.float16, enabled=self.use_amp):
                out = self.net(b["points"], b["category"])
            if self.task == "cls":
                tot += float(F.cross_entropy(out.logits.float(), b["category"], reduction="sum"))
                hits += int((out.logits.argmax(-1) == b["category"]).sum())
                count += b["category"].numel()
                nb += b["category"].numel()
            else:
                lab = b["labels"]
                valid = lab >= 0
                ce = F.cross_entropy(out.logits.float().transpose(1, 2), lab.clamp_min(0), reduction="none")
                tot += float((ce * valid).sum())
                nb += int(valid.sum())
                pred = restricted_argmax(out.logits, b["category"], self.part_mask)
                hits += int(((pred == lab) & valid).sum())
                count += int(valid.sum())
        return tot / max(1, nb), 100.0 * hits / max(1, count)

    @torch.no_grad()
    def predict(self, indices) -> Predictions:
        """Predict clouds ``indices`` with the current weights (segmenter: restricted to the true
        category)."""
        self.net.eval()
        idx = np.asarray(indices, np.int64)
        cat_true = self.source.category_ids()[idx]
        if self.task == "cls":
            ds = PointNetDataset(self.source, idx, self.cfg.num_points, _seed_of(self.cfg.seed, "test"))
            preds = []
            for batch in DataLoader(
                ds, batch_size=self.cfg.eval_batch_size, num_workers=self.cfg.num_workers
            ):
                b = self._to(batch)
                with torch.autocast(self.device.type, dtype=torch.float16, enabled=self.use_amp):
                    preds.append(self.net(b["points"], b["category"]).logits.argmax(-1).cpu())
            cat_pred = torch.cat(preds).numpy() if preds else np.zeros(0, np.int64)
            return Predictions(idx, cat_true, cat_pred, [], [])
        labels_true, labels_pred = [], []
        rng_seed = _seed_of(self.cfg.seed, "test")
        for i in idx:
            pts, cat, lab = self.source.get(int(i))
            p = torch.from_numpy(pts).to(self.device)
            if self.cfg.eval_points is not None:
                sel = np.random.default_rng([rng_seed, int(i)]).choice(
                    len(pts), min(self.cfg.eval_points, len(pts)), replace=False
                )
                q = p[torch.from_numpy(sel).to(self.device)]
            else:
                q = p
            c = torch.tensor([cat], device=self.device)
            with torch.autocast(self.device.type, dtype=torch.float16, enabled=self.use_amp):
                logits = self.net(q[None], c).logits
            pred = restricted_argmax(logits, c, self.part_mask)[0]
            if self.cfg.eval_points is not None:
                nn_idx = torch.cat([torch.cdist(chunk, q).argmin(1) for chunk in p.split(4096)])
                pred = pred[nn_idx]
            labels_true.append(lab)
            labels_pred.append(pred.cpu().numpy())
        return Predictions(idx, cat_true, cat_true.copy(), labels_true, labels_pred)

    # ------------------------------------------------------------------ checkpoints

    def fingerprint(self) -> str:
        """Digest of everything that must match for a checkpoint to be resumed."""
        blob = json.dumps(
            {
                **settings_key(self.cfg, self.model_cfg, TRAJECTORY_NEUTRAL),
                "task": self.task,
                "trunk": self.trunk,
                "train": np.asarray(self.fold.train).tolist(),
                "init": self.init_tag,
                "world": self.world,
                "source": getattr(self.source, "name", ""),
            },
            sort_keys=True,
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def state(self, epoch: int, step: int, rows: list, best: tuple) -> dict:
        return {
            "model": self.net.state_dict(),
            "opt": self.opt.state_dict(),
            "scaler": self.scaler.state_dict(),
            "epoch": epoch,
            "step": step,
            "rows": rows,
            "best": best,
            "fingerprint": self.fingerprint(),
            "cfg": dataclasses.asdict(self.cfg),
            "model_cfg": dataclasses.asdict(self.model_cfg),
            "task": self.task,
            "space": {"categories": self.space.categories, "part_names": self.space.part_names},
        }

    def _try_resume(self):
        if self.ckpt_dir is None or not (self.ckpt_dir / "last.pt").is_file():
            return None
        ck = torch.load(self.ckpt_dir / "last.pt", map_location=self.device, weights_only=False)
        if ck.get("fingerprint") != self.fingerprint():
            log.warning("%s: settings changed, not resuming (starting over)", self.ckpt_dir / "last.pt")
            return None
        self.net.load_state_dict(ck["model"])
        self.opt.load_state_dict(ck["opt"])
        self.scaler.load_state_dict(ck["scaler"])
        return ck

    def load_best(self) -> None:
        """Load the selected weights (``best.pt``) into the model."""
        if self.ckpt_dir is not None and (self.ckpt_dir / "best.pt").is_file():
            ck = torch.load(self.ckpt_dir / "best.pt", map_location=self.device, weights_only=False)
            self.net.load_state_dict(ck["model"])
        elif getattr(self, "_best_state", None) is not None:
            self.net.load_state_dict(self._best_state)

    def _stopped(self, epochs_done: int, best: tuple) -> bool:
        """Early stopping: ``patience`` epochs have passed since the best validation epoch ``best[2]``."""
        p = self.cfg.patience
        return p is not None and epochs_done > 0 and epochs_done - best[2] >= p

    def _write_log(self, rows: list, final: bool = False) -> None:
        if self.ckpt_dir is None or self.rank != 0 or not rows:
            return
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
        write_bytes(self.ckpt_dir / "log.csv", buf.getvalue().encode())
        if self.cfg.plot and (final or (self.cfg.plot_every and len(rows) % self.cfg.plot_every == 0)):
            plot_curves(rows, self.ckpt_dir / "curves.png", title=f"PointNet {self.task}")

    # ------------------------------------------------------------------ training loop

    def fit(self) -> FitResult:
        """Train (or resume) for ``cfg.epochs`` epochs, keep the best validation epoch; load it at the end."""
        rows, step, start, best = [], 0, 0, (-math.inf, -math.inf, 0)
        self._best_state = None
        ck = self._try_resume()
        if ck is not None:
            rows, step, start, best = list(ck["rows"]), ck["step"], ck["epoch"], tuple(ck["best"])
            log.info("resumed %s at epoch %d", self.ckpt_dir, start)
        end = start if self._stopped(start, best) else self.cfg.epochs  # a run that stopped early stays stopped
        bar = tqdm(
            range(start, end),
            desc=f"pointnet-{self.task}",
            unit="ep",
            leave=False,
            disable=not self.cfg.progress or self.rank != 0,
            initial=start,
            total=self.cfg.epochs,
        )
        for epoch in bar:
            t0 = time.perf_counter()
            lr = lr_at(self.cfg, self.task, step * self.global_batch, self.samples_per_epoch)
            mom = bn_momentum_at(self.cfg, self.task, step * self.global_batch, self.samples_per_epoch)
            train_loss, train_acc, step = self._train_epoch(epoch, step)
            val_loss, val_acc = self._validate()
            key = (val_acc, -val_loss) if len(self.val_idx) else (epoch, 0.0)
            improved = key > best[:2]
            if improved:
                best = (key[0], key[1], epoch + 1)
            rows.append(
                {
                    "epoch": epoch + 1,
                    "lr": lr,
                    "bn_momentum": mom,
                    "train_loss": train_loss,
                    "train_acc": train_acc,
                    "val_loss": val_loss,
                    "val_acc": val_acc,
                    "seconds": time.perf_counter() - t0,
                }
            )
            stop = self._stopped(epoch + 1, best) or epoch + 1 == self.cfg.epochs
            if self.rank == 0 and self.ckpt_dir is not None:
                if improved:
                    atomic_torch_save(
                        {"model": self.net.state_dict(), "epoch": epoch + 1}, self.ckpt_dir / "best.pt"
                    )
                if stop or (epoch + 1) % self.cfg.checkpoint_every == 0:
                    atomic_torch_save(self.state(epoch + 1, step, rows, best), self.ckpt_dir / "last.pt")
            elif improved:
                self._best_state = {k: v.detach().clone() for k, v in self.net.state_dict().items()}
            self._write_log(rows)
            bar.set_postfix(loss=f"{train_loss:.3f}", acc=f"{train_acc:.1f}", val=f"{val_acc:.1f}")
            if stop:
                break
        bar.close()
        if self.distributed:
            dist.barrier()  # rank 0 has written best.pt
        self._write_log(rows, final=True)
        self.load_best()
        best_val = rows[best[2] - 1]["val_acc"] if best[2] else float("nan")
        return FitResult(int(best[2]), float(best_val), len(rows), rows)
