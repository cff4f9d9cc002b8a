"""Benchmark: reaching a grasp (IK, collision world, trajectory optimisation, RRT-Connect fallback) on the CPU.

Run with ``python -m bishtorch.benchmarks.bm_plan`` (writes ``experiments/benchmarks/plan.json``). The world is the
default workspace at ``R_octree = 2 cm`` (:func:`bishtorch.testing.scenes.plan.box_grid`): the table layer, a 6 x 4
x 10 cm target object (occupied; its surface points clear the voxels within ``2 R_octree``) and a wall between the
scan end (:data:`~bishtorch.testing.scenes.plan.Q_SCAN_END`) and the object. Timed:

- ``ik_20x16``: :func:`~bishtorch.plan.ik.solve_ik` of 20 candidate pre-grasp poses (top grasps around the
  object, yaw in 18 deg steps) x 16 seeds;
- ``world``: obstacle mask, clearing around the object and the distance transform;
- ``plan_wall``: :func:`~bishtorch.plan.trajopt.plan_grasp` of one grasp behind the wall (IK 16 seeds, approach,
  transit, dense validation), target <= 1 s;
- ``plan_free``: the same grasp without the wall (the straight line is valid);
- ``trajopt_forced``: :func:`~bishtorch.plan.trajopt.optimize_trajectories` with noise-free seeds (the blocked
  straight line must be bent by Adam);
- ``rrt``: :func:`~bishtorch.plan.rrt.rrt_connect` alone on the wall scene;
- ``ompl``: :func:`~bishtorch.plan.sampling.ompl_connect` (OMPL's RRT-Connect, simplified) alone on the same
  problem, in the same run; ``ompl_raw`` without the simplification. For both samplers the JSON also holds the
  joint-space length of the returned path (``length_rad``, median over the repeats' paths, each a fresh search).

Each is timed with 1 torch thread and with the default count (the machine has 2 cores shared with other jobs).
"""

import math
import os

import torch

from bishtorch.benchmarks.common import cpu_only_args, time_fn, write_result
from bishtorch.plan.collision import CollisionModel, DistanceField
from bishtorch.plan.ik import IKCfg, solve_ik
from bishtorch.plan.rrt import RRTCfg, rrt_connect
from bishtorch.plan.sampling import OMPLCfg, ompl_connect
from bishtorch.plan.trajopt import PlanCfg, TrajOptCfg, approach_poses, optimize_trajectories, plan_grasp
from bishtorch.robot.kinematics import Robot
from bishtorch.testing.scenes.plan import Q_SCAN_END, box_grid, down_pose

OBJECT = ((0.92, -0.22, 0.0), (0.98, -0.18, 0.10))
WALL = ((0.6, 0.0, 0.0), (1.3, 0.1, 0.45))
GRASP = (0.95, -0.2, 0.085)


def _object_points(step: float = 0.005) -> torch.Tensor:
    """``[P, 3]`` points on the object's faces (what the segmented cloud of the target would hold)."""
    lo, hi = torch.tensor(OBJECT[0], dtype=torch.float64), torch.tensor(OBJECT[1], dtype=torch.float64)
    axes = [torch.arange(float(lo[a]), float(hi[a]) + 1e-9, step, dtype=torch.float64) for a in range(3)]
    g = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    on = ((g - lo).abs() < 1e-9) | ((g - hi).abs() < 1e-9)
    return g[on.any(-1)]


def _grasps(n: int = 20) -> torch.Tensor:
    """``[n, 4, 4]`` top grasps at the object, yaw ``k * 180 / n`` deg."""
    out = []
    for k in range(n):
        a = math.pi * k / n
        T = down_pose(GRASP)
        Rz = torch.tensor([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0, 0, 1.0]],
                          dtype=torch.float64)
        T[:3, :3] = Rz @ T[:3, :3]
        out.append(T)
    return torch.stack(out)


def _length(path) -> float:
    return float("nan") if path is None else float((path[1:] - path[:-1]).norm(dim=1).sum())


def _sampler_row(fn, repeats: int) -> dict:
    """Time ``fn() -> (path | None, status)`` (each call a fresh search); found count, the statuses of the misses,
    median path length."""
    outs = []
    t = time_fn(lambda: outs.append(fn()), repeats=repeats)
    found = [p for p, _ in outs if p is not None]
    lengths = sorted(_length(p) for p in found)
    return {**_ms(t), "found": len(found), "calls": len(outs), "misses": [s for p, s in outs if p is None],
            "length_rad": lengths[len(lengths) // 2] if lengths else None,
            "waypoints": int(found[-1].shape[0]) if found else 0}


def _ompl(model, q0, q_pre, cfg: OMPLCfg):
    path, stats = ompl_connect(model, q0, q_pre[None], cfg)
    return path, f"{stats['status']} after {stats['solve_s']:.2f} s"


def _ms(t: dict) -> dict:
    return {"median_ms": 1e3 * t["median_s"], "iqr_ms": 1e3 * t["iqr_s"], "n": t["n"]}


def run(repeats: int = 5, threads=(1, None)) -> dict:
    """Time the stages (module docstring); returns the JSON payload."""
    robot = Robot.load(dtype=torch.float32)
    q0 = torch.tensor(Q_SCAN_END)
    pts = _object_points()
    grasps = _grasps().float()
    pre = approach_poses(grasps, PlanCfg().approach_distance, 1)[:, 0]
    grids = {"wall": box_grid([OBJECT, WALL], resolution=0.02), "free": box_grid([OBJECT], resolution=0.02)}
    models = {k: CollisionModel(robot, DistanceField.from_grid(g, clear_points=pts)) for k, g in grids.items()}
    q_pre = solve_ik(robot, pre[:1], IKCfg(), q_ref=q0).best[0]
    res: dict = {"grid_shape": list(grids["wall"].logodds.shape), "resolution": 0.02, "object_points": len(pts),
                 "spheres": len(models["wall"].links), "targets_ms": {"plan_wall": 1000.0},
                 "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None, "runs": []}
    default_threads = torch.get_num_threads()
    for nt in threads:
        torch.set_num_threads(nt or default_threads)
        row: dict = {"threads": torch.get_num_threads()}
        ik = solve_ik(robot, pre, IKCfg(num_seeds=16), q_ref=q0)
        t = time_fn(lambda: solve_ik(robot, pre, IKCfg(num_seeds=16), q_ref=q0), repeats=repeats)
        row["ik_20x16"] = {**_ms(t), "reachable": int(ik.reachable.sum()),
                           "converged_fraction": float(ik.converged.float().mean())}
        row["world"] = _ms(time_fn(lambda: DistanceField.from_grid(grids["wall"], clear_points=pts), repeats=repeats))
        for name in ("wall", "free"):
            out = plan_grasp(models[name], q0, grasps[0])
            row[f"plan_{name}"] = {**_ms(time_fn(lambda m=models[name]: plan_grasp(m, q0, grasps[0]), repeats=repeats)),
                                   "status": out.status, "method": out.method, "waypoints": 0 if out.q is None
                                   else int(out.q.shape[0]), "phases_s": {k: v for k, v in out.seconds.items()
                                                                         if isinstance(v, float)}}
        forced = TrajOptCfg(num_seeds=4, noise=0.0)
        path, stats = optimize_trajectories(models["wall"], q0, q_pre[None], forced)
        t = time_fn(lambda c=forced: optimize_trajectories(models["wall"], q0, q_pre[None], c), repeats=repeats)
        row["trajopt_forced"] = {**_ms(t), "found": path is not None, **stats}
        # the samplers on the same problem in this run; each RRT call gets the next seed (a fresh search, as OMPL's)
        seeds = iter(range(10**6))
        row["rrt"] = _sampler_row(
            lambda s=seeds: (rrt_connect(models["wall"], q0, q_pre, RRTCfg(seed=next(s))), "not found"), repeats)
        row["ompl"] = _sampler_row(lambda: _ompl(models["wall"], q0, q_pre, OMPLCfg()), repeats)
        row["ompl_raw"] = _sampler_row(lambda: _ompl(models["wall"], q0, q_pre, OMPLCfg(simplify=False)), repeats)
        res["runs"].append(row)
    torch.set_num_threads(default_threads)
    return res


def main(argv=None):
    a = cpu_only_args(argv, __doc__, "the planner's collision world is built on the CPU")
    payload = run(a.repeats)
    path = write_result("plan", payload)
    for row in payload["runs"]:
        print(f"threads={row['threads']}: " + ", ".join(
            f"{k} {v['median_ms']:.0f} ms" for k, v in row.items() if isinstance(v, dict) and "median_ms" in v))
        for k in ("plan_wall", "plan_free"):
            print(f"  {k}: {row[k]['status']} via {row[k]['method']}")
        for k in ("rrt", "ompl", "ompl_raw"):
            print(f"  {k}: found {row[k]['found']}/{row[k]['calls']} (misses: {row[k]['misses']}), median length "
                  f"{row[k]['length_rad']} rad")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
