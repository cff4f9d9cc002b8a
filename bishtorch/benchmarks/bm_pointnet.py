"""PointNet training throughput (samples/s): one Adam step (forward + backward + update), TF widths.

Batch 32 × 2,048 points, classification and part segmentation, on CPU (and CUDA when available, with and
without float16 autocast). Each variant (:data:`VARIANTS`) runs in a process of its own (its memory, and the
runtime settings that act at process start), and their steps are timed from here, interleaved, so that a change
in the machine's load hits all of them alike:

- ``fast``: the default model (``layout="channels_last"``, with the fused BatchNorm + ReLU + max kernels of
  :mod:`baselines.pointnet.fused` on the CPU);
- ``unfused``: channels last, ``fused=False``; ``twin``: ``layout="channels_first"``, the ``[B, C, N]`` twin;
- ``before``: the model file of an earlier commit (``--before REV``, default ``eae88ee``: the ``nn.Conv1d``
  model before the layouts), read with ``git show``;
- ``before_stock``: the same earlier model with the runtime as it was then (the allocator's defaults).

All but ``before_stock`` run with the project's runtime, as ``bishtorch train`` (:mod:`bishtorch.threads`:
torch's large tensors on huge pages, :mod:`bishtorch.memory` with ``all_blocks``); each child's settings are
recorded (``env``).
Medians over repeats: ``before`` / ``fast`` is the speed-up of the code alone, ``before_stock`` / ``fast`` that
of code and runtime together. Default variants: ``fast``, ``before``, ``before_stock`` (``--models``: each
holds up to ~5 GB at 2,048 points).
From the throughput it estimates the wall time of the paper's Table III PointNet protocol (10 repetitions ×
4 folds × 500 epochs, ~214 training clouds per fold on the 15-category PSB, 10 % held out for validation) — an
estimate, not a measurement.

Run: ``python -m bishtorch.benchmarks.bm_pointnet`` (writes ``experiments/benchmarks/pointnet.json``).
"""

import importlib.util
import json
import os
import statistics
import subprocess
import tempfile
import time

import torch

import baselines.pointnet.model as pointnet_model
from bishtorch.benchmarks.common import write_result
from bishtorch.device import synchronize
from bishtorch.memory import retain_freed_memory
from bishtorch.paths import REPO_ROOT
from bishtorch.threads import HUGE_PAGES, thread_state

#: the commit whose model ``before`` times (the last one with ``nn.Conv1d`` layers)
BEFORE = "eae88ee"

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


def model_at(rev: str):
    """``baselines/pointnet/model.py`` as of commit ``rev``, imported as a module (``None`` without git)."""
    try:
        src = subprocess.run(["git", "show", f"{rev}:baselines/pointnet/model.py"], cwd=REPO_ROOT,
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    with tempfile.TemporaryDirectory() as tmp:
        file = os.path.join(tmp, "model.py")
        with open(file, "w") as f:
            f.write(src)
        spec = importlib.util.spec_from_file_location(f"pointnet_model_{rev}", file)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    return mod


def make_step(
    task: str,
    device: str,
    batch: int = 32,
    points: int = 2048,
    amp: bool = False,
    categories: int = 15,
    parts: int = 60,
    layout: str = "channels_last",
    fused: bool = True,
    module=None,
):
    """A closure running one training step on fixed random inputs (built here so inputs cannot drift).

    ``module``: a model module of another commit (:func:`model_at`), whose default settings are used."""
    g = torch.Generator().manual_seed(0)
    mod = module or pointnet_model
    cfg = mod.PointNetCfg() if module is not None else mod.PointNetCfg(layout=layout, fused=fused)
    net = mod.build_model(task, cfg, categories, parts).to(device).train()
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
            loss = loss + 1e-3 * mod.feature_transform_regularizer(out.feature_transform)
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


#: the timed variants: model settings, the commit of the model file (``None``: this one) and the runtime
#: (``"project"``: huge pages and freed memory kept, as ``bishtorch train``; ``"stock"``: the allocator's defaults)
VARIANTS = {
    "fast": {"fused": True, "layout": "channels_last", "rev": None, "runtime": "project"},
    "unfused": {"fused": False, "layout": "channels_last", "rev": None, "runtime": "project"},
    "twin": {"fused": False, "layout": "channels_first", "rev": None, "runtime": "project"},
    "before": {"rev": BEFORE, "runtime": "project"},
    "before_stock": {"rev": BEFORE, "runtime": "stock"},
}
MODELS = tuple(VARIANTS)
DEFAULT_MODELS = ("fast", "before", "before_stock")


def _worker(conn, task: str, device: str, points: int, amp: bool, variant: dict, threads: int | None) -> None:
    """Child process of :func:`process_step`: build the variant's model, run a step per request."""
    if threads is not None:
        torch.set_num_threads(threads)
    if variant["runtime"] == "project":
        retain_freed_memory(all_blocks=True)
    if variant["rev"] is not None:
        module = model_at(variant["rev"])
        if module is None:
            raise RuntimeError(f"bm_pointnet: cannot read the model of commit {variant['rev']} (git show failed)")
        step = make_step(task, device, points=points, amp=amp, module=module)
    else:
        step = make_step(task, device, points=points, amp=amp, layout=variant["layout"], fused=variant["fused"])
    conn.send(thread_state())
    while conn.recv():
        step()
        synchronize(device)
        conn.send(True)


def process_step(task: str, device: str, points: int, amp: bool, variant: dict, threads: int | None):
    """A step closure of a variant run in a process of its own (each keeps its own memory, and the runtime
    settings that act at process start can differ). ``.env`` holds the child's settings; call ``.close()``."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    saved = {k: os.environ.pop(k) for k in HUGE_PAGES if k in os.environ}
    if variant["runtime"] == "project":
        os.environ.update(HUGE_PAGES)
    try:
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker, args=(child, task, device, points, amp, variant, threads), daemon=True)
        proc.start()
    finally:
        for k in HUGE_PAGES:
            os.environ.pop(k, None)
        os.environ.update(saved)

    def step():
        parent.send(True)
        parent.recv()

    def close():
        parent.send(False)
        proc.join(timeout=60)

    step.env = parent.recv()
    step.close = close
    return step


def interleaved(fns: dict, repeats: int) -> dict:
    """Time each step closure ``repeats`` times, round-robin after one warm-up each; seconds per name. (The
    closures of :func:`process_step` return once their worker has synchronised its device.)"""
    for f in fns.values():
        f()
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return times


def run(device: str = "cpu", repeats: int = 5, threads: int | None = None, before: str | None = BEFORE,
        points: int = 2048, models: tuple = DEFAULT_MODELS, name: str = "pointnet") -> dict:
    """Measure and write ``pointnet.json``; returns the payload.

    Args:
        device: first device (CUDA is added when available and ``device="cpu"``).
        repeats: timed steps per model and case (after one warm-up step each).
        threads: ``torch.set_num_threads`` for the CPU runs (``None``: torch's default).
        before: commit whose model is timed as ``before`` (``None``: skip it).
        points: points per cloud (the paper's 2,048).
        name: the result file's name.
        models: which of :data:`MODELS` to time (``fast`` always). Each runs in a process of its own that keeps
            its peak memory (~5 GB for segmentation at 2,048 points with freed memory kept, 3.7 GB without).
    """
    if threads is not None:
        torch.set_num_threads(threads)
    devices = [device] + (["cuda"] if device == "cpu" and torch.cuda.is_available() else [])
    if before and model_at(before) is None:  # no git here (a copied tree): the earlier model cannot be read
        before = None
    models = ("fast", *[m for m in models if m != "fast" and (before or VARIANTS[m]["rev"] is None)])
    variants = {m: {**VARIANTS[m], "rev": before} if VARIANTS[m]["rev"] else VARIANTS[m] for m in models}
    payload = {"batch": 32, "points": points, "what": "one Adam step: forward + backward + update",
               "load_avg_start": [round(x, 2) for x in os.getloadavg()], "before": before,
               "variants": variants, "env": {}, "runs": {}}
    for dev in devices:
        for amp in [False, True] if torch.device(dev).type == "cuda" else [False]:
            tag = f"{dev}{'-amp' if amp else ''}"
            sps = {}
            for task in ("cls", "seg"):
                fns = {m: process_step(task, dev, points, amp, v, threads) for m, v in variants.items()}
                payload["env"] = {m: f.env for m, f in fns.items()}
                times = interleaved(fns, repeats)
                for f in fns.values():
                    f.close()
                med = {k: statistics.median(v) for k, v in times.items()}
                sps[task] = 32 / med["fast"]
                payload["runs"][f"{tag}/{task}"] = {
                    "samples_per_s": {k: 32 / m for k, m in med.items()},
                    "median_step_s": med,
                    **{f"speedup_vs_{k}": med[k] / med["fast"] for k in med if k != "fast"},
                    "times_s": times,
                    "threads": torch.get_num_threads(),
                }
            payload["runs"][f"{tag}/table3_estimate"] = table3_estimate(sps)
    write_result(name, payload, device=devices[-1])
    return payload


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--before", default=BEFORE, help="commit whose model is timed as 'before' ('' to skip)")
    p.add_argument("--points", type=int, default=2048)
    p.add_argument("--name", default="pointnet", help="result file name (experiments/benchmarks/NAME.json)")
    p.add_argument("--models", default=",".join(DEFAULT_MODELS),
                   help=f"comma-separated subset of {','.join(MODELS)}")
    a = p.parse_args(argv)
    models = tuple(m for m in a.models.split(",") if m)
    unknown = sorted(set(models) - set(MODELS))
    if unknown:
        p.error(f"--models: unknown {unknown}; choose from {', '.join(MODELS)}")
    res = run(a.device, repeats=a.repeats, threads=a.threads, before=a.before or None, points=a.points,
              models=models, name=a.name)
    print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "times_s"} for k, v in res["runs"].items()},
                     indent=1))
    return 0


if __name__ == "__main__":
    main()
