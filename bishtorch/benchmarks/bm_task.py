"""Benchmark: the whole planning of one grasping task (grasp planning + motion planning) on the CPU.

Run with ``python -m bishtorch.benchmarks.bm_task`` (writes ``experiments/benchmarks/task.json``). The scene is
:func:`bishtorch.testing.scenes.task.build` (a 14 cm mug and a hammer, 160 x 120 camera, 12 scan poses, fused,
clustered and segmented against a 64 px bank); the task is "grasp the cup by its handle". Timed, with the scene
stages done once beforehand: :func:`bishtorch.task.grasp_task` from the segmented clusters to the chosen grasp and
its trajectory (target choice, GPD-style candidates on the predicted handle against the whole map, the collision
world from the occupancy grid, IK + motion planning in score order), target <= 2 s; and its two phases as reported
in ``TaskResult.seconds``. Each with 1 torch thread and with the default count. """

import os

import torch

from bishtorch.benchmarks.common import cpu_only_args, time_fn, write_result
from bishtorch.robot import Robot
from bishtorch.task import grasp_task
from bishtorch.testing.scenes.task import TASK_CFG, build


def run(repeats: int = 3, threads=(1, None)) -> dict:
    """Time the task planning (module docstring); returns the JSON payload."""
    w = build(0, 0)
    st = w["stages"]
    robot = Robot.load(dtype=torch.float32)

    def task():
        return grasp_task((w["fused"], st.segmentation, st.clusters), w["occ"], robot, "cup", "handle", TASK_CFG,
                          q_scan=w["scan"].q, object_categories=w["objects"], seconds=st.phase_seconds())

    res: dict = {"scene": "bishtorch.testing.scenes.task.build(0, 0): mug (x1.6) + hammer, 160x120, 12 poses",
                 "map_points": len(w["fused"]), "grid_shape": list(w["occ"].logodds.shape),
                 "targets_ms": {"task": 2000.0},
                 "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None, "runs": []}
    default_threads = torch.get_num_threads()
    for nt in threads:
        torch.set_num_threads(nt or default_threads)
        r = task()
        t = time_fn(task, repeats=repeats)
        res["runs"].append({"threads": torch.get_num_threads(),
                            "task": {"median_ms": 1e3 * t["median_s"], "iqr_ms": 1e3 * t["iqr_s"], "n": t["n"]},
                            "success": r.success, "cause": r.cause, "candidates": r.num_candidates,
                            "grasp_rank": r.grasp_rank, "method": r.evaluation.get("plan_method"),
                            "phases_s": {k: r.seconds[k] for k in ("grasp_planning", "motion_planning", "world")
                                         if k in r.seconds}})
    torch.set_num_threads(default_threads)
    return res


def main(argv=None):
    a = cpu_only_args(argv, __doc__, "the planner's collision world is built on the CPU")
    payload = run(a.repeats)
    path = write_result("task", payload)
    for row in payload["runs"]:
        print(f"threads={row['threads']}: task {row['task']['median_ms']:.0f} ms (success {row['success']}, "
              f"{row['candidates']} candidates, grasp {row['grasp_rank']} via {row['method']}), "
              f"phases {', '.join(f'{k} {v:.2f} s' for k, v in row['phases_s'].items())}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
