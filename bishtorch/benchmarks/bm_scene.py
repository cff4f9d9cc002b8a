"""Benchmark: the scene pipeline on the full default scan path (16 poses, 640 x 480 Astra-S-like camera).

Run with ``python -m bishtorch.benchmarks.bm_scene`` (writes ``experiments/benchmarks/scene.json``). The scene is one
procedural jug (``make_object("jug", 0)``) placed on the table with seed 0; the path is
``configs/scan/default.yaml`` solved by IK once (timed separately, not part of the targets). Timed:

- ``simulate_fuse``: :func:`~bishtorch.scene.scan.simulate_scan` (ray casting + noise) + TSDF fusion
  (:func:`~bishtorch.perception.stages.fuse_scan`, ``ScenePipelineCfg().fusion``), target <= 10 s;
- ``clusters``: table plane + Euclidean clusters (:func:`~bishtorch.perception.stages.extract_objects`), target
  <= 0.5 s;
- ``view_filter``: the viewpoint-aware filter of the jug's cluster against the 16 poses with the fused map as
  occluders, the binned occluder test (default ``cell_size``) and the all-pairs one (``cell_size=None``),
  target <= 10 ms; both must give the same result. Timed with 1 torch thread and the default count (the
  best is reported: on a loaded 2-core machine two threads wait on each other).
"""

import dataclasses
import os
import time

import torch

from bishtorch.benchmarks.common import cpu_only_args, time_fn, write_result
from bishtorch.data.procedural import make_object
from bishtorch.paths import REPO_ROOT
from bishtorch.perception.stages import extract_objects, fuse_scan
from bishtorch.perception.viewpoint_filter import ViewFilterCfg, viewpoint_filter
from bishtorch.scene.noise import NoiseCfg
from bishtorch.scene.scan import simulate_scan
from bishtorch.scene.scan_path import load_scan_cfg, make_scan_path
from bishtorch.scene.tabletop import make_scene
from bishtorch.sensor.camera import load_camera_cfg
from bishtorch.task.flow import ScenePipelineCfg


def _ms(t: dict) -> dict:
    return {"median_ms": 1e3 * t["median_s"], "iqr_ms": 1e3 * t["iqr_s"], "n": t["n"]}


def run(repeats: int = 3) -> dict:
    """Time the stages (module docstring); returns the JSON payload."""
    cam = load_camera_cfg(REPO_ROOT / "configs" / "camera" / "astra_s.yaml")
    t0 = time.perf_counter()
    path = make_scan_path(load_scan_cfg(REPO_ROOT / "configs" / "scan" / "default.yaml"))
    ik_s = time.perf_counter() - t0
    scene = make_scene([make_object("jug", 0)], seed=0)
    res: dict = {"device": "cpu", "camera": dataclasses.asdict(cam), "poses": len(path), "ik_s": ik_s,
                 "scene": "make_scene([make_object('jug', 0)], seed=0)",
                 "load_average_start": list(os.getloadavg())}
    state = {}
    fusion = ScenePipelineCfg().fusion
    res["fusion"] = dataclasses.asdict(fusion)

    def sim_fuse():
        state["scan"] = simulate_scan(scene, path, cam, NoiseCfg(), seed=0)
        state["map"] = fuse_scan(state["scan"], cam, fusion)

    res["simulate_fuse"] = {**_ms(time_fn(sim_fuse, warmup=1, repeats=repeats)), "target_ms": 10_000.0}
    t0 = time.perf_counter()
    simulate_scan(scene, path, cam, NoiseCfg(), seed=0)
    res["simulate_fuse"]["simulate_ms_once"] = 1e3 * (time.perf_counter() - t0)
    surfels = state["map"]
    res["map_surfels"] = len(surfels)
    seg = extract_objects(surfels, scene=scene)
    res["clusters"] = {**_ms(time_fn(lambda: extract_objects(surfels, scene=scene), repeats=repeats)),
                       "target_ms": 500.0, "sizes": [len(c) for c in seg.clusters],
                       "purity": [c.purity for c in seg.clusters]}
    cluster = next(c for c in seg.clusters if c.object_id == 1).cloud
    poses = state["scan"].poses
    out = {}
    prev = torch.get_num_threads()
    for name, cell in (("binned", ViewFilterCfg().cell_size), ("all_pairs", None)):
        cfg = ViewFilterCfg(cell_size=cell)
        out[name] = viewpoint_filter(cluster, poses, surfels, cfg)
        runs = []
        for nt in sorted({1, prev}):
            torch.set_num_threads(nt)
            t = time_fn(lambda cfg=cfg: viewpoint_filter(cluster, poses, surfels, cfg), repeats=max(repeats, 9))
            runs.append({"threads": nt, **_ms(t)})
        torch.set_num_threads(prev)
        best = min(runs, key=lambda r: r["median_ms"])
        res[f"view_filter_{name}"] = {**best, "runs": runs, "cell_size": cell, "target_ms": 10.0}
    a, b = out["binned"], out["all_pairs"]
    res["view_filter_equal"] = bool((a.mask == b.mask).all() and (a.unoccluded == b.unoccluded).all())
    res["view_filter_accepted"] = int(a.mask.sum())
    res["view_filter_pairs_tested"] = int(a.tested.sum())
    res["load_average_end"] = list(os.getloadavg())
    return res


def main(argv=None):
    ns = cpu_only_args(argv, __doc__, "the scene simulation runs in Open3D on the CPU")
    res = run(ns.repeats)
    path = write_result("scene", {"cpu": res})
    print(f"IK {res['ik_s']:.1f} s (not timed against a target), map {res['map_surfels']} surfels")
    for k in ("simulate_fuse", "clusters", "view_filter_binned", "view_filter_all_pairs"):
        r = res[k]
        print(f"{k}: {r['median_ms']:.1f} ms (IQR {r['iqr_ms']:.1f}, n={r['n']}; target {r['target_ms']:.0f} ms)")
    print(f"filter results equal: {res['view_filter_equal']}; load average {res['load_average_end']}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
