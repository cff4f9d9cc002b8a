"""Benchmark: the look-again view choice (target <= 0.2 s) and the grasp refinement, on the CPU.

Run with ``python -m bishtorch.benchmarks.bm_look_again`` (writes ``experiments/benchmarks/look_again.json``). The
scene is the task tests' mug and hammer (:mod:`bishtorch.testing.scenes.task`) scanned along the first third of its
path (4 of 12 poses: the mug's far side unseen), its occupancy grid at ``R_octree = 2 cm`` and the motion planner's
collision world. Timed:

- ``score``: :func:`~bishtorch.perception.next_view.view_scores` of the default 96 candidates against the unknown
  voxels around the mug (at most ``NextViewCfg.max_targets``);
- ``choose``: :func:`~bishtorch.task.look_again.choose_views`, the whole choice (targets, candidates, scores, IK
  of the best ``LookAgainCfg.top_k``, limits and collision check), target <= 0.2 s;
- ``refine``: :func:`~bishtorch.task.refine.refine_grasps` of the best mug-handle candidates
  (``RefineCfg.num_grasps``), each as it is and turned (``RefineCfg.iters`` Adam steps).

The machine has 2 cores shared with other jobs: the load average is recorded, and the medians are upper bounds.
"""

import os

import torch

from bishtorch.benchmarks.common import cpu_only_args, time_fn, write_result
from bishtorch.perception.next_view import unknown_targets, view_candidates, view_scores
from bishtorch.perception.occupancy import build_occupancy
from bishtorch.robot.kinematics import Robot
from bishtorch.task import LookAgainCfg, RefineCfg, choose_views, collision_world, refine_grasps
from bishtorch.testing.scenes.task import CAM, OCC_CFG, TASK_CFG, build, mug_handle


def _setup():
    w = build(0, 0)
    scan = w["scan"].prefix(4)
    occ = build_occupancy(scan.frames.depth, scan.poses, CAM, OCC_CFG)
    robot = Robot.load(dtype=torch.float32)
    st, f = w["stages"], w["fused"]
    mug = mug_handle(w)
    cl, rows, gp = mug["cluster"], mug["rows"], mug["plan"]
    world = collision_world(occ, robot, None, scan.q, TASK_CFG, st.segmentation.plane, f.points)
    grasp_world = collision_world(occ, robot, cl.cloud.points, scan.q, TASK_CFG, st.segmentation.plane, f.points)
    turn = torch.diag(torch.tensor([1.0, -1.0, -1.0, 1.0], dtype=torch.float64))
    top = gp.grasps.poses[:RefineCfg().num_grasps].double()
    grasps = torch.stack([top, top @ turn], 1).reshape(-1, 4, 4)
    pts = cl.cloud.points
    return {"occ": occ, "world": world, "grasp_world": grasp_world, "q": scan.q[-1], "lo": pts.amin(0) - 0.1,
            "hi": pts.amax(0) + 0.1, "grasps": grasps, "part": f.points[rows], "points": f.points}


def run(repeats: int = 7) -> dict:
    s = _setup()
    la = LookAgainCfg()
    targets = unknown_targets(s["occ"], s["lo"], s["hi"], max_targets=la.views.max_targets)
    poses = view_candidates(((s["lo"] + s["hi"]) / 2).float(), la.views)
    res: dict = {"targets_s": {"choose": 0.2}, "load_average": list(os.getloadavg()), "torch_threads":
                 torch.get_num_threads(), "unknown_targets": len(targets), "candidates": len(poses)}
    t = time_fn(lambda: view_scores(s["occ"], poses, targets, CAM, la.views), repeats=repeats)
    res["score"] = {k: t[k] for k in ("median_s", "iqr_s", "n")}
    choice = choose_views(s["occ"], s["world"], s["q"], s["lo"], s["hi"], CAM, la)
    t = time_fn(lambda: choose_views(s["occ"], s["world"], s["q"], s["lo"], s["hi"], CAM, la), repeats=repeats)
    res["choose"] = {**{k: t[k] for k in ("median_s", "iqr_s", "n")}, "reachable": int(choice.q.shape[0]),
                     "best_score": choice.best_score}
    rc = RefineCfg()
    out = refine_grasps(s["grasps"], s["part"], s["points"], s["grasp_world"], s["q"], TASK_CFG.hand,
                        TASK_CFG.plan.approach_distance, rc)
    t = time_fn(lambda: refine_grasps(s["grasps"], s["part"], s["points"], s["grasp_world"], s["q"], TASK_CFG.hand,
                                      TASK_CFG.plan.approach_distance, rc), warmup=0, repeats=max(3, repeats // 2))
    res["refine"] = {**{k: t[k] for k in ("median_s", "iqr_s", "n")}, "grasps": len(s["grasps"]),
                     "iters": rc.iters, "mean_cost_drop": float((out.start_cost - out.cost).mean())}
    return res


def main(argv=None):
    a = cpu_only_args(argv, __doc__, "one small problem, CPU-bound", repeats=7)
    torch.set_num_threads(1)
    payload = run(a.repeats)
    path = write_result("look_again", payload)
    for k in ("score", "choose", "refine"):
        print(f"{k}: {payload[k]['median_s'] * 1e3:.0f} ms median (IQR {payload[k]['iqr_s'] * 1e3:.0f} ms)")
    print(f"load average {payload['load_average']}; wrote {path}")


if __name__ == "__main__":
    main()
