"""DDP on two CPU processes (gloo): the ranks agree with each other and with one process on the same global
batch.

What must be equal for the comparison to hold: the global batch (2 ranks × 4 = 1 process × 8; the
``DistributedSampler`` blocks of the two ranks together are the single process's batch), the per-sample data
(seeded by sample, not by rank), no BatchNorm (per-rank batch statistics differ from the global batch's) and
no dropout (per-rank masks). The TF regulariser is a batch *sum*, which the trainer scales by the world size
so the DDP gradient average equals the single-process sum; it stays on.
"""

import dataclasses
import os
import socket
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from baselines.pointnet.config import TrainCfg
from baselines.pointnet.model import PointNetCfg
from baselines.pointnet.trainer import Trainer
from tests.baselines import ToyDataset

TASKS = ("cls", "seg")
MODEL = PointNetCfg(width=0.125, batch_norm=False, dropout_cls=0.0, dropout_seg=0.0)


def _cfg(task: str) -> TrainCfg:
    return TrainCfg(
        task=task,
        epochs=2,
        batch_size=8,
        num_points=64,
        val_fraction=0.0,
        device="cpu",
        progress=False,
        plot=False,
        augment="rotate_jitter",
        lr=0.01,
    )


def _train(task: str, epochs: int = 2) -> dict:
    toy = ToyDataset(per_category=10, num_points=120)
    fold = SimpleNamespace(
        train=np.arange(15), test=np.arange(15, 20)
    )  # 15 training clouds -> one global batch of 8 per epoch
    tr = Trainer(toy, fold, dataclasses.replace(_cfg(task), epochs=epochs), MODEL, task=task)
    if epochs:
        tr.fit()
    return {k: v.detach().clone() for k, v in tr.net.state_dict().items()}


def _worker(rank: int, world: int, port: int, out: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    try:
        for task in TASKS:
            torch.save(_train(task), os.path.join(out, f"{task}_rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ddp_states(tmp_path_factory):
    out = tmp_path_factory.mktemp("ddp")
    mp.spawn(_worker, args=(2, _free_port(), str(out)), nprocs=2, join=True)  # one spawn for both tasks
    return out


@pytest.mark.parametrize("task", TASKS)
def test_two_ranks_agree_with_single_process(ddp_states, task):
    r0 = torch.load(ddp_states / f"{task}_rank0.pt")
    r1 = torch.load(ddp_states / f"{task}_rank1.pt")
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        single, init = _train(task), _train(task, epochs=0)
    finally:
        torch.set_num_threads(n)
    moved = 0.0
    for k in r0:
        torch.testing.assert_close(r0[k], r1[k], rtol=0, atol=0, msg=f"ranks differ: {k}")
        # float32 sums in another order (gloo all-reduce vs one backward): tiny differences only
        torch.testing.assert_close(r0[k], single[k], rtol=1e-4, atol=1e-5, msg=f"DDP != single process: {k}")
        moved = max(moved, float((single[k] - init[k]).abs().max()))
    assert moved > 1e-2  # the comparison is not between untrained weights
