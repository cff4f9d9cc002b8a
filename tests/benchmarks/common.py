"""Benchmark helpers: honest timing (median and IQR over repeats, device synced) and JSON with metadata.

Benchmarks are not tests: pytest does not collect ``bm_*.py``. Run them with ``bishtorch bench``
(or ``python -m tests.benchmarks.bm_<name>``); results go to ``experiments/benchmarks/<name>.json``.
"""

import json
import os
import platform
import statistics
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import torch

from bishtorch.paths import REPO_ROOT

RESULTS_DIR = REPO_ROOT / "experiments" / "benchmarks"


def sync(device: torch.device | str | None = None) -> None:
    if device is not None and torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)


def time_fn(fn: Callable[[], object], *, device=None, warmup: int = 1, repeats: int = 7,
            min_time_s: float = 0.0) -> dict:
    """Time ``fn`` ``repeats`` times after ``warmup`` calls; returns seconds (median, IQR, all)."""
    for _ in range(warmup):
        fn()
        sync(device)
    times = []
    t_begin = time.perf_counter()
    while len(times) < repeats or time.perf_counter() - t_begin < min_time_s:
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    q = statistics.quantiles(times, n=4) if len(times) >= 2 else [times[0]] * 3
    return {"median_s": statistics.median(times), "iqr_s": q[2] - q[0], "n": len(times), "times_s": times}


def metadata(device: torch.device | str = "cpu") -> dict:
    device = torch.device(device)
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain"], cwd=REPO_ROOT, capture_output=True,
                                    text=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        commit, dirty = "unknown", None
    meta = {
        "commit": commit,
        "dirty_worktree": dirty,
        "torch": torch.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "device": str(device),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if device.type == "cuda":
        meta["cuda"] = torch.version.cuda
        meta["gpu"] = torch.cuda.get_device_name(device)
    return meta


def write_result(name: str, payload: dict, device="cpu", results_dir: Path | None = None) -> Path:
    """Write ``{"meta": ..., "results": payload}`` atomically to ``<results_dir>/<name>.json``."""
    out_dir = Path(results_dir or RESULTS_DIR)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"meta": metadata(device), "results": payload}, indent=1))
    os.replace(tmp, path)
    return path
