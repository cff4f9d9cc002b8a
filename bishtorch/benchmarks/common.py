"""Benchmark helpers: honest timing (median and IQR over repeats, device synced) and JSON with metadata.

Benchmarks are not tests: pytest does not collect ``bm_*.py``. Run them with ``bishtorch bench``
(or ``python -m bishtorch.benchmarks.bm_<name>``); results go to ``experiments/benchmarks/<name>.json`` (or
``$BISHTORCH_BENCH_DIR``).
"""

import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

from bishtorch.device import synchronize
from bishtorch.paths import REPO_ROOT
from bishtorch.provenance import metadata, write_json

RESULTS_DIR = Path(os.environ.get("BISHTORCH_BENCH_DIR") or REPO_ROOT / "experiments" / "benchmarks")
"""Where results go: ``$BISHTORCH_BENCH_DIR`` if set (``scripts/gpu_check.py`` points it at ``$OUT``), else the
checked-in ``experiments/benchmarks``."""


sync = synchronize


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


def write_result(name: str, payload: dict, device="cpu", results_dir: Path | None = None) -> Path:
    """Write ``{"meta": ..., "results": payload}`` atomically to ``<results_dir>/<name>.json``."""
    return write_json(Path(results_dir or RESULTS_DIR) / f"{name}.json", {"meta": metadata(device), "results": payload})


def cpu_only_args(argv, doc: str, why: str, repeats: int = 3):
    """``--device`` and ``--repeats`` of a CPU-only benchmark: another device is noted on stderr and the benchmark
    runs on the CPU (its JSON says ``cpu``), so that ``bishtorch bench --device cuda`` goes on to the others."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--device", default="cpu", help=f"CPU only ({why})")
    parser.add_argument("--repeats", type=int, default=repeats)
    args = parser.parse_args(argv)
    if args.device != "cpu":
        print(f"--device {args.device}: this benchmark runs on the CPU only ({why}); measuring on cpu",
              file=sys.stderr)
    return args
