"""PointNet training throughput (samples/s): one Adam step (forward + backward + update), TF widths.

Batch 32 × 2,048 points, classification and part segmentation, on CPU (and CUDA when available, with and
without float16 autocast). Median over repeats. From the throughput it estimates the wall time of the paper's
Table III PointNet protocol (10 repetitions × 4 folds × 500 epochs, ~214 training clouds per fold on the
15-category PSB, 10 % held out for validation) — an estimate, not a measurement.

Run: ``python -m bishtorch.benchmarks.bm_pointnet`` (writes ``experiments/benchmarks/pointnet.json``).
"""

import json

import torch

from baselines.pointnet.model import PointNetCfg, build_model, feature_transform_regularizer
from bishtorch.benchmarks.common import time_fn, write_result

#: Table III on PSB: 285 clouds, 15 categories, 4 folds -> ~214 training clouds, 10 % validation.
TABLE3 = {
    "repetitions": 10,
    "folds": 4,
    "epochs": 500,
    "train_clouds": 214,
    "val_fraction": 0.1,
    "batch": 32,
    "categories": 15,
    "parts": 60,
}


def make_step(
    task: str,
    device: str,
    batch: int = 32,
    points: int = 2048,
    amp: bool = False,
    categories: int = 15,
    parts: int = 60,
):
    """A closure running one training step on fixed random inputs (built here so inputs cannot drift)."""
    g = torch.Generator().manual_seed(0)
    net = build_model(task, PointNetCfg(), categories, parts).to(device).train()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    x = torch.rand(batch, points, 3, generator=g).to(device)
    cat = torch.randint(0, categories, (batch,), generator=g).to(device)
    lab = torch.randint(0, parts, (batch, points), generator=g).to(device)
    scaler = torch.amp.GradScaler(torch.device(device).type, enabled=amp)

    def step():
        opt.zero_grad(set_to_none=True)
        with torch.autocast(torch.device(device).type, dtype=torch.float16, enabled=amp):
            out = net(x, cat)
            if task == "cls":
                loss = torch.nn.functional.cross_entropy(out.logits.float(), cat)
            else:
                loss = torch.nn.functional.cross_entropy(out.logits.float().transpose(1, 2), lab)
            loss = loss + 1e-3 * feature_transform_regularizer(out.feature_transform)
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()

    return step


def table3_estimate(samples_per_s: dict) -> dict:
    """Estimated hours of one Table III PointNet run (classifier + segmenter per fold) from the throughput."""
    t = TABLE3
    n_fit = round(t["train_clouds"] * (1 - t["val_fraction"]))
    per_epoch = n_fit // t["batch"] * t["batch"]  # last partial batch dropped, as TF
    samples = t["repetitions"] * t["folds"] * t["epochs"] * per_epoch
    hours = {task: samples / sps / 3600 for task, sps in samples_per_s.items()}
    return {
        "training_samples_per_task": samples,
        "hours_per_task": hours,
        "hours_total": sum(hours.values()),
        "note": "estimate: training steps only; validation (~21 clouds/epoch, forward only) and the test "
        "passes add roughly 5-10 %",
    }


def run(device: str = "cpu", repeats: int = 5, threads: int | None = None) -> dict:
    """Measure and write ``pointnet.json``; returns the payload.

    Args:
        device: first device (CUDA is added when available and ``device="cpu"``).
        repeats: timed steps per case (after one warm-up step).
        threads: ``torch.set_num_threads`` for the CPU runs (``None``: torch's default).
    """
    if threads is not None:
        torch.set_num_threads(threads)
    devices = [device] + (["cuda"] if device == "cpu" and torch.cuda.is_available() else [])
    payload = {"batch": 32, "points": 2048, "what": "one Adam step: forward + backward + update", "runs": {}}
    for dev in devices:
        for amp in [False, True] if torch.device(dev).type == "cuda" else [False]:
            tag = f"{dev}{'-amp' if amp else ''}"
            sps = {}
            for task in ("cls", "seg"):
                r = time_fn(make_step(task, dev, amp=amp), device=dev, warmup=1, repeats=repeats)
                sps[task] = 32 / r["median_s"]
                payload["runs"][f"{tag}/{task}"] = {
                    "samples_per_s": sps[task],
                    "median_step_s": r["median_s"],
                    "iqr_s": r["iqr_s"],
                    "n": r["n"],
                    "threads": torch.get_num_threads(),
                }
            payload["runs"][f"{tag}/table3_estimate"] = table3_estimate(sps)
    write_result("pointnet", payload, device=devices[-1])
    return payload


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=None)
    a = p.parse_args(argv)
    print(json.dumps(run(a.device, repeats=a.repeats, threads=a.threads), indent=1))
    return 0


if __name__ == "__main__":
    main()
