"""Benchmark: 40 views at 256 x 256 of a 3,000-surfel cloud, batched kernel vs the loop reference.

Run with ``python -m bishtorch.benchmarks.bm_render`` (writes ``experiments/benchmarks/render.json``).
The cloud is :func:`tests.pipeline.test_render.blob_cloud` (noisy ellipsoid, 20 x 14 x 10 cm, 1 cm
disks, seed 0). The loop reference is timed on one view and extrapolated to 40 (it is pure Python).
"""

import os
import time

import torch

from bishtorch._reference.rasterize import rasterize_surfels_naive
from bishtorch.benchmarks.common import sync, time_fn, write_result
from bishtorch.ops.rasterize import rasterize_surfels
from bishtorch.pipeline.views import (
    ViewsCfg,
    camera_distance,
    camera_poses,
    cloud_frame,
    invert_rigid,
    view_rotations,
)
from bishtorch.structures import CloudBatch
from bishtorch.testing.samples import blob_cloud


def make_inputs(device="cpu", num_clouds=1, num_points=3000):
    """The benchmark batch (clouds differ by seed) and the per-view world-to-camera transforms."""
    batch = CloudBatch.from_clouds([blob_cloud(num_points, seed=s) for s in range(num_clouds)])
    batch = CloudBatch(*(t.to(device) for t in batch))
    center, r_bb = cloud_frame(batch.points, batch.lengths)
    rho = camera_distance(r_bb, 256.0, 256)
    w2c = invert_rigid(camera_poses(view_rotations(ViewsCfg()).float().to(device), rho))
    return batch, batch.points - center[:, None], w2c


def kernel_closure(device="cpu", num_clouds=1, backend="auto"):
    """One call of the kernel on the benchmark batch (``backend``: auto = numba on CPU, torch on CUDA)."""
    batch, centred, w2c = make_inputs(device, num_clouds)

    def output():
        out = rasterize_surfels(centred, batch.normals, batch.radii, batch.lengths, w2c, 256, 256.0, backend=backend)
        sync(device)
        return out

    return output


def _stats(t: dict, per: float = 1.0) -> dict:
    return {"median_ms": 1e3 * t["median_s"] / per, "iqr_ms": 1e3 * t["iqr_s"] / per, "n": t["n"]}


def run(device="cpu", repeats: int = 5, configs=((1, "numba"), (2, "numba"), (2, "torch")),
        naive_views=(16,)) -> dict:
    """Time the renderer (1 and 4 clouds per call) and the loop reference.

    Args:
        configs: ``(threads, backend)`` pairs to time on CPU (numba: the CPU kernel; torch: the CUDA kernel's
            code on CPU).

    Returns:
        the JSON payload.
    """
    device = torch.device(device)
    res: dict = {"device": str(device), "image_size": 256, "views": 40, "points": 3000,
                 "cloud": "blob_cloud(3000, seed=s): noisy ellipsoid 20x14x10 cm, radius 1 cm"}
    prev = torch.get_num_threads()
    runs = []
    for nt, backend in configs if device.type == "cpu" else ((prev, "torch"),):
        torch.set_num_threads(nt)
        for nc in (1, 4):
            fn = kernel_closure(device, nc, backend)
            t = time_fn(fn, device=device, warmup=1, repeats=repeats)
            cpu0 = time.process_time()
            fn()
            cpu_ms = 1e3 * (time.process_time() - cpu0) / nc
            runs.append({"threads": nt, "backend": backend, "clouds_per_call": nc, **_stats(t, per=nc),
                         "cpu_time_ms_one_call": cpu_ms})
    torch.set_num_threads(prev)
    res["kernel_per_cloud_40_views"] = runs

    # loop reference: a few views of cloud 0, extrapolated to 40; also checks exact agreement
    batch, centred, w2c = make_inputs("cpu", 1)
    res["load_average"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    ref_s, equal = [], True
    for v in naive_views:
        args = (centred, batch.normals, batch.radii, batch.lengths, w2c[:, v:v + 1], 256, 256.0)
        t0 = time.perf_counter()
        ref = rasterize_surfels_naive(*args)
        ref_s.append(time.perf_counter() - t0)
        equal = equal and torch.equal(ref, rasterize_surfels(*args))
    naive_40 = 40 * sum(ref_s) / len(ref_s) if ref_s else None
    res["naive"] = {"views_timed": list(naive_views), "seconds_per_view": ref_s,
                    "extrapolated_40_views_s": naive_40, "kernel_equals_naive": equal if ref_s else None}
    best = min(r["median_ms"] for r in runs)
    res["speedup_vs_naive_batched"] = naive_40 * 1e3 / best if ref_s else None
    res["target_ms_per_cloud"] = 50.0
    return res


def main(argv=None):
    """CPU always; CUDA too with ``--device cuda`` (or ``auto``) when available."""
    import argparse

    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--device", default="cpu")
    device = args.parse_args(argv).device
    payloads = {"cpu": run("cpu")}
    if device != "cpu" and torch.cuda.is_available():
        payloads["cuda"] = run("cuda", naive_views=())
    path = write_result("render", payloads, device="cuda" if "cuda" in payloads else "cpu")
    for name, p in payloads.items():
        for r in p["kernel_per_cloud_40_views"]:
            print(f"{name} threads={r['threads']} backend={r['backend']} "
                  f"clouds/call={r['clouds_per_call']}: {r['median_ms']:.1f} ms/cloud "
                  f"(IQR {r['iqr_ms']:.1f}, cpu {r['cpu_time_ms_one_call']:.0f})")
        if p["naive"]["views_timed"]:
            nv = p["naive"]
            print(f"naive: {nv['extrapolated_40_views_s']:.1f} s / 40 views (extrapolated), "
                  f"speed-up {p['speedup_vs_naive_batched']:.0f}x, exact: {nv['kernel_equals_naive']}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
