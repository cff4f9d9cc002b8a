"""``bishtorch grasp REC.mcap category=jug part=handle [out=DIR] [overrides]``: the main job, complete.

Composes ``configs/grasp.yaml`` into :class:`~bishtorch.cli.settings.GraspCfg` and runs
:func:`bishtorch.task.recorded.grasp_recording`: it reads the MCAP recording, runs what ``bishtorch segment-scene``
runs (TSDF fusion,
table plane and clusters, the image bank, the viewpoint-aware BiSH-PA on every cluster), builds the occupancy grid
from the recording's depth frames and camera poses (:func:`~bishtorch.perception.occupancy.build_occupancy`), takes the
start configuration from ``/joint_states`` at the last frame and runs the part-based grasping task
(:func:`bishtorch.task.grasp_task`: the most confident cluster of ``category``, GPD-style grasps on its ``part``,
IK and a collision-free motion). The task sees only what the pipeline sees; a recording with ground truth adds the
check of the chosen grasp against it (``ground_truth`` in ``result.json``, never used for planning).

Writes to ``out`` (default ``outputs/grasp/<recording stem>``), each file complete or not at all (staged in a
temporary folder, ``result.json`` last):

- ``grasp.png``: the segmented scene (clusters coloured by predicted part) from above and from the side, with the
  chosen grasp's finger and palm boxes, its frame (approach red, closing green, axis blue) and the tool path;
- ``grasp.mcap``: the recording with the derived data appended (``/map/fused``, ``/map/clusters``,
  ``/segmentation/parts`` and, for a planned grasp, ``/grasp``: a foxglove.SceneUpdate of the finger / palm boxes
  and the tool path, the pose and the joint trajectory in the ``bishtorch.derived.grasp`` metadata);
- ``result.json``: ``status`` (``planned`` / ``failed``), ``cause`` (:data:`bishtorch.task.CAUSES`), the message,
  the chosen grasp (``world <- hand`` and as the robot's ``grasp_frame``), the trajectory (waypoints, joint-space
  and tool-path length), the per-phase seconds, the clusters (as ``segment-scene``) and the task's record.

Exit codes: 0 a planned grasp; 1 a named task failure (one line on stderr: the cause and what happened; the files
are written); 2 bad input (a bad recording, no ``/joint_states`` at the last frame, an unknown category or part,
no cluster at all: one line on stderr, nothing written). Settings: ``configs/grasp.yaml`` (``configs/scene.yaml``
plus ``part``, ``occupancy``, ``task``).
"""

import dataclasses
import sys
from pathlib import Path

from bishtorch.cli.common import run_command
from bishtorch.cli.scene import bank_source, input_errors
from bishtorch.cli.settings import GraspCfg
from bishtorch.config.convert import ConfigError, build

__all__ = ["settings_record", "run", "main"]

USAGE = ("usage: bishtorch grasp REC.mcap category=NAME part=NAME [out=DIR] [key=value ...]\n"
         "  e.g. bishtorch grasp outputs/demo/scan.mcap category=cup part=handle out=/tmp/grasp\n"
         "  settings: configs/grasp.yaml (configs/scene.yaml + occupancy.*, task.*)\n"
         "  exit codes: 0 grasp planned, 1 task failure (its cause), 2 bad input")


def settings_record(cfg: GraspCfg) -> dict:
    """The settings written to ``result.json``."""
    return {k: dataclasses.asdict(getattr(cfg, k)) for k in ("pipeline", "occupancy", "task", "data")}


def make_cfg(d: dict) -> GraspCfg:
    if d.get("part") is not None:
        d["part"] = str(d["part"])
    return build(GraspCfg, d)


def run(cfg: GraspCfg) -> dict:
    """Run ``bishtorch grasp`` with typed settings; returns what is written to ``result.json``.

    Raises:
        RecordingError, SceneError, ConfigError, TaskError: bad input (nothing written).
    """
    from bishtorch.device import resolve_device
    from bishtorch.task.recorded import grasp_recording

    if not cfg.recording:
        raise ConfigError("no recording given: bishtorch grasp REC.mcap category=NAME part=NAME [key=value ...]")
    path = Path(cfg.recording)
    out = Path(cfg.out) if cfg.out else Path("outputs") / "grasp" / path.stem
    if not cfg.category or cfg.part is None or cfg.part == "":
        raise ConfigError("need category=NAME and part=NAME (e.g. category=jug part=handle)")
    return grasp_recording(path, out, bank_source(cfg), cfg.pipeline, resolve_device(cfg.device), cfg.category,
                           cfg.part, cfg.occupancy, cfg.task, cfg.pose_tolerance_ns, settings_record(cfg))


def show(result: dict) -> int:
    g = result["grasp"]
    sec = result["seconds"]
    if result["status"] != "planned":
        print(f"bishtorch grasp: {result['cause']}: {' '.join(result['message'].split())}", file=sys.stderr)
    else:
        tr = g["trajectory"]
        print(f"{result['recording']}: grasp of the {g['category']} by its {g['part']} planned on cluster "
              f"{g['target_cluster']} (score {g['grasp_score']:.3f}, candidate {g['grasp_rank']} of "
              f"{g['candidates']}); trajectory of {tr['waypoints']} waypoints, {tr['tool_length_m']:.2f} m of tool "
              "path")
    print("  seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in sec.items()))
    for p in result["files"]:
        print(f"  wrote {p}")
    return 0 if result["status"] == "planned" else 1


def main(argv: list[str]) -> int:
    return run_command("bishtorch grasp", argv, USAGE, "grasp", make_cfg, run, show, errors=input_errors(),
                       recording="REC.mcap category=NAME part=NAME [key=value ...]")
