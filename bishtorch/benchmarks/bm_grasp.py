"""Benchmark: part-targeted grasp planning (GPD-style candidates + analytic quality) on a 3,000-point part
within a 30,000-point scene, batched ops vs the loop twins.

Run with ``python -m bishtorch.benchmarks.bm_grasp`` (writes ``experiments/benchmarks/grasp.json``). The scene is
:func:`bishtorch.testing.scenes.grasp.jug_scene` (jug body + handle, two boxes, a table; float32 like a fused
``SurfelMap``); the target part is the handle. Defaults: GPD hand (``configs/hand/gpd.yaml``), 30 samples,
8 orientations, 10 finger placements. The loop twin of the hand search is timed on a few samples (float64)
and extrapolated to 30; it also checks that the batched search agrees with it on those samples.
"""

import os
import time

import torch

from bishtorch._reference.grasp import gripper_collision_naive, search_hands_naive
from bishtorch.benchmarks.common import sync, time_fn, write_result
from bishtorch.grasp import CandidateCfg, HandCfg, generate_grasps, grasp_quality, plan_grasps
from bishtorch.grasp.candidates import (
    gripper_collision,
    hand_orientations,
    local_frames,
    sample_part_points,
    search_hands,
)
from bishtorch.testing.scenes.grasp import jug_scene


def make_inputs(device="cpu", dtype=torch.float32):
    pts, nrm, part = jug_scene(30000, 3000, seed=0)
    return pts.to(device, dtype), nrm.to(device, dtype), part.to(device)


def _stats(t: dict) -> dict:
    return {"median_ms": 1e3 * t["median_s"], "iqr_ms": 1e3 * t["iqr_s"], "n": t["n"]}


def run(device="cpu", repeats: int = 7, threads=(1, 2), naive_samples: int = 2) -> dict:
    """Time candidate generation, quality and the whole plan; the loop twin on ``naive_samples`` samples."""
    device = torch.device(device)
    hand, cfg = HandCfg(), CandidateCfg()
    pts, nrm, part = make_inputs(device)
    res: dict = {"device": str(device), "scene_points": int(pts.shape[0]), "part_points": int(part.sum()),
                 "scene": "jug_scene(30000, 3000, seed=0): jug body + handle (target), two boxes, table; float32",
                 "hand": "gpd", "num_samples": cfg.num_samples, "num_orientations": cfg.num_orientations,
                 "num_finger_placements": cfg.num_finger_placements, "target_ms": 500.0}
    prev = torch.get_num_threads()
    runs = []
    for nt in threads if device.type == "cpu" else (prev,):
        torch.set_num_threads(nt)

        def gen():
            out = generate_grasps(pts, nrm, part, hand, cfg)
            sync(device)
            return out

        grasps = gen()

        def quality(grasps=grasps):
            out = grasp_quality(grasps, pts, nrm, hand, part_mask=part)
            sync(device)
            return out

        def plan():
            out = plan_grasps(pts, nrm, part, hand, cfg)
            sync(device)
            return out

        runs.append({"threads": nt, "generate": _stats(time_fn(gen, device=device, repeats=repeats)),
                     "quality": _stats(time_fn(quality, device=device, repeats=repeats)),
                     "plan": _stats(time_fn(plan, device=device, repeats=repeats)),
                     "grasps": len(grasps), "stage_counts": grasps.stage_counts})
    torch.set_num_threads(prev)
    res["runs"] = runs
    res["load_average"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None

    if naive_samples:
        p64, n64, part_c = (t.cpu() for t in make_inputs("cpu", torch.float64))
        s = sample_part_points(part_c, cfg.num_samples, cfg.seed)[:naive_samples]
        rot = hand_orientations(local_frames(p64, n64, s, cfg.nn_radius_frames), cfg.num_orientations)
        fast = search_hands(p64, part_c, s, rot, hand, cfg)
        t0 = time.perf_counter()
        ref = search_hands_naive(p64, part_c, s, rot, hand, cfg)
        t_search = time.perf_counter() - t0
        ok = fast.fingers_free & (fast.num_closing > 0)
        t0 = time.perf_counter()
        col_ref = gripper_collision_naive(fast.rotations[ok], fast.origins[ok], p64, hand)
        t_col = time.perf_counter() - t0
        equal = all(torch.equal(getattr(fast, k), v) if v.dtype != torch.float64 else
                    torch.allclose(getattr(fast, k), v, atol=1e-12) for k, v in ref.items())
        equal = equal and torch.equal(gripper_collision(fast.rotations[ok], fast.origins[ok], p64, hand), col_ref)
        per_sample = (t_search + t_col) / naive_samples
        res["naive"] = {"samples_timed": naive_samples, "search_s": t_search, "collision_s": t_col,
                        "extrapolated_30_samples_s": per_sample * cfg.num_samples, "fast_equals_naive": equal}
        best = min(r["generate"]["median_ms"] for r in runs)
        res["speedup_generate_vs_naive"] = per_sample * cfg.num_samples * 1e3 / best
    return res


def main(argv=None):
    """CPU always; CUDA too with ``--device cuda`` (or ``auto``) when available."""
    import argparse

    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--device", default="cpu")
    args.add_argument("--repeats", type=int, default=7)
    ns = args.parse_args(argv)
    payloads = {"cpu": run("cpu", repeats=ns.repeats)}
    if ns.device != "cpu" and torch.cuda.is_available():
        payloads["cuda"] = run("cuda", repeats=ns.repeats, naive_samples=0)
    path = write_result("grasp", payloads, device="cuda" if "cuda" in payloads else "cpu")
    for name, p in payloads.items():
        for r in p["runs"]:
            print(f"{name} threads={r['threads']}: generate {r['generate']['median_ms']:.0f} ms "
                  f"(IQR {r['generate']['iqr_ms']:.0f}), quality {r['quality']['median_ms']:.0f} ms, "
                  f"plan {r['plan']['median_ms']:.0f} ms (target {p['target_ms']:.0f}); {r['grasps']} grasps, "
                  f"stages {r['stage_counts']}")
        if "naive" in p:
            nv = p["naive"]
            print(f"naive: {nv['extrapolated_30_samples_s']:.1f} s / 30 samples (extrapolated from "
                  f"{nv['samples_timed']}), speed-up {p['speedup_generate_vs_naive']:.0f}x, "
                  f"exact: {nv['fast_equals_naive']}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
