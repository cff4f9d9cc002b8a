"""``bishtorch grasp REC.mcap category=jug part=handle [out=DIR] [overrides]``: the main job, complete.

Reads the MCAP recording, runs what ``bishtorch segment-scene`` runs (:mod:`bishtorch.cli.scene`: TSDF fusion,
table plane and clusters, the image bank, the viewpoint-aware BiSH-PA on every cluster), builds the occupancy grid
from the recording's depth frames and camera poses (:func:`~bishtorch.scene.occupancy.build_occupancy`), takes the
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
import io
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from bishtorch.cli.scene import (
    SceneRun,
    SegmentSceneCfg,
    _ground_truth,
    bank_segmenter,
    cluster_records,
    fuse_and_cluster,
    part_clouds,
    publish_staged,
    read_scan,
    recording_args,
    scene_colors,
    segment_scan,
)
from bishtorch.config.convert import ConfigError, build
from bishtorch.grasp import CandidateCfg, HandCfg
from bishtorch.pipeline.bank import BankMismatchError
from bishtorch.pipeline.segmenter import BishSegmenter
from bishtorch.scene.occupancy import OccupancyCfg, build_occupancy
from bishtorch.scene.pipeline import Scan, SceneError
from bishtorch.scene.recording import RecordingError, append_derived
from bishtorch.task import TaskCfg, TaskError, TaskResult, evaluate_grasp, grasp_task, part_index

__all__ = ["GraspCfg", "DemoGraspCfg", "start_configuration", "plan_scene_grasp", "grasp_boxes", "tool_path",
           "grasp_record", "grasp_picture", "write_grasp_files", "run", "main"]


def _occupancy_default() -> OccupancyCfg:
    return OccupancyCfg(hi=(1.35, 0.5, 0.4), ray_stride=4)      # as configs/trials.yaml


def _task_default() -> TaskCfg:
    return TaskCfg(max_grasps=40, candidates=CandidateCfg(num_samples=60))


@dataclass
class GraspCfg(SegmentSceneCfg):
    """``bishtorch grasp`` (``configs/grasp.yaml``): :class:`~bishtorch.cli.scene.SegmentSceneCfg` (``category``
    is required here) plus

    Attributes:
        part: the part to grasp (label name or index as text).
        occupancy: the occupancy grid of the recording's frames.
        task: grasp and motion planning.
    """

    part: str | None = None
    occupancy: OccupancyCfg = field(default_factory=_occupancy_default)
    task: TaskCfg = field(default_factory=_task_default)


@dataclass
class DemoGraspCfg:
    """The demo's grasp (``scene.grasp`` in ``configs/demo.yaml``): the task on the demo scene.

    Attributes:
        enabled: run it.
        category, part: the request.
        occupancy, task: as for :class:`GraspCfg`.
    """

    enabled: bool = True
    category: str = "cup"
    part: str = "handle"
    occupancy: OccupancyCfg = field(default_factory=_occupancy_default)
    task: TaskCfg = field(default_factory=_task_default)


# ----------------------------------------------------------------------------------------------------------------
# The task on a segmented scan
# ----------------------------------------------------------------------------------------------------------------

def start_configuration(scan: Scan, source: str = "the recording") -> torch.Tensor:
    """The scan's joint states ``[F', 6]`` (the frames that have them, in order), the last one the start.

    Raises:
        RecordingError: no ``/joint_states`` message at the last frame (or none at all).
    """
    q = torch.as_tensor(scan.q, dtype=torch.float64).reshape(len(scan), -1)
    if q.shape[1] != 6 or not bool(torch.isfinite(q[-1]).all()):
        none = q.shape[1] != 6 or not bool(torch.isfinite(q).all(1).any())
        why = "has no /joint_states" if none else "has no /joint_states message at its last frame"
        raise RecordingError(f"{source} {why} (joint_1 .. joint_6): the task starts from the last scan "
                             "configuration")
    return q[torch.isfinite(q).all(1)]


def plan_scene_grasp(run_: SceneRun, scan: Scan, cam, segmenter: BishSegmenter, category: str, part: str,
                     occupancy: OccupancyCfg, task: TaskCfg, q_scan: torch.Tensor, robot=None
                     ) -> tuple[TaskResult, dict[str, float]]:
    """Occupancy grid of the scan's frames + :func:`~bishtorch.task.grasp_task` on the segmented scene
    ``run_`` (no ground truth: the pipeline's own view). Returns the result and the seconds of the steps outside
    the task (``robot``, ``occupancy``).

    Raises:
        TaskError: unknown category or part.
    """
    from bishtorch.robot.kinematics import Robot

    sec: dict[str, float] = {}
    t = time.perf_counter()
    robot = robot or Robot.load(dtype=torch.float32)
    sec["robot"] = time.perf_counter() - t
    t = time.perf_counter()
    occ = build_occupancy(scan.frames.depth, scan.poses, cam, occupancy)
    sec["occupancy"] = time.perf_counter() - t
    names = {c: tuple(n) for c, n in segmenter.bank.label_names.items()}
    res = grasp_task((run_.surfels, run_.segmentation, run_.clusters), occ, robot, category, part, task,
                     q_scan=q_scan, label_names=names,
                     seconds={"cluster_extraction": run_.seconds.get("clusters", 0.0),
                              "fusion": run_.seconds.get("fuse", 0.0)})
    res.seconds["filter"] = sum(float(r.seconds.get("filter", 0.0)) for r in run_.clusters)
    res.seconds["classification_segmentation"] = sum(float(r.seconds.get(k, 0.0)) for r in run_.clusters
                                                     for k in ("render", "categorize", "segment"))
    res.seconds.update(sec)
    return res, sec


def grasp_boxes(T: torch.Tensor, hand: HandCfg) -> list[tuple[np.ndarray, np.ndarray]]:
    """The hand's two finger boxes and its palm box at ``T`` (``world <- hand``): ``[(world <- box, size)]``
    (hand frame: :mod:`bishtorch.grasp.hand`; x approach, y closing, z axis, origin at the fingers' base)."""
    T = np.asarray(torch.as_tensor(T).detach().cpu().double(), np.float64).reshape(4, 4)
    y = hand.aperture / 2 + hand.finger_width / 2
    local = [((hand.hand_depth / 2, -y, 0.0), (hand.hand_depth, hand.finger_width, hand.hand_height)),
             ((hand.hand_depth / 2, y, 0.0), (hand.hand_depth, hand.finger_width, hand.hand_height))]
    if hand.palm_depth > 0:
        local.append(((-hand.palm_depth / 2, 0.0, 0.0), (hand.palm_depth, hand.palm_width, hand.palm_height)))
    out = []
    for c, s in local:
        B = np.eye(4)
        B[:3, 3] = c
        out.append((T @ B, np.array(s, np.float64)))
    return out


def tool_path(robot, trajectory: torch.Tensor | None, frame: str = "grasp_frame") -> np.ndarray | None:
    """``[N, 3]`` positions of ``frame`` along the joint trajectory (``None`` without one)."""
    if trajectory is None or not len(trajectory):
        return None
    with torch.no_grad():
        T = robot.frame_pose(torch.as_tensor(trajectory).to(robot.dtype).to(robot.device), frame)
    return T[:, :3, 3].detach().cpu().double().numpy()


def grasp_record(res: TaskResult, path_xyz: np.ndarray | None = None) -> dict:
    """JSON-ready outcome: status, cause, message, the chosen grasp, the trajectory's size, per-phase seconds."""
    traj = res.trajectory
    joint_len = None if traj is None else float((traj[1:] - traj[:-1]).double().norm(dim=1).sum())
    tool_len = None if path_xyz is None else float(np.linalg.norm(np.diff(path_xyz, axis=0), axis=1).sum())

    def lst(t):
        return None if t is None else t.detach().cpu().double().tolist()

    return {
        "status": "planned" if res.planned else "failed", "cause": res.cause, "message": res.message,
        "category": res.category, "part": res.part_name, "target_cluster": res.target_cluster,
        "grasp_pose": lst(res.grasp), "grasp_frame_pose": lst(res.grasp_frame),
        "grasp_score": None if math.isnan(res.grasp_score) else res.grasp_score, "grasp_rank": res.grasp_rank,
        "candidates": res.num_candidates, "tried": res.num_tried, "plan_status": res.plan_status,
        "trajectory": {"waypoints": 0 if traj is None else len(traj), "approach_start": res.approach_start,
                       "joint_length_rad": joint_len, "tool_length_m": tool_len},
        "q_start": lst(res.q_start), "seconds": {k: float(v) for k, v in res.seconds.items()},
    }


def _box_edges(B: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``[12, 2, 3]`` edges of a box."""
    c = np.array([[i, j, k] for i in (-0.5, 0.5) for j in (-0.5, 0.5) for k in (-0.5, 0.5)]) * s
    w = c @ B[:3, :3].T + B[:3, 3]
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.stack([w[[a, b]] for a, b in pairs])


def grasp_picture(path: Path, run_: SceneRun, res: TaskResult, hand: HandCfg, path_xyz: np.ndarray | None,
                  title: str) -> Path:
    """``grasp.png``: the segmented scene from above (x-y) and from the side (x-z) with the chosen grasp's boxes,
    frame and tool path (when one was planned)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from bishtorch.provenance import write_bytes

    P = run_.surfels.points.double().numpy()
    col = scene_colors(run_).astype(np.float64) / 255.0
    in_cluster = np.zeros(len(P), bool)
    for cl in run_.segmentation.clusters:
        in_cluster[cl.index.cpu().numpy()] = True
    bg = np.nonzero(~in_cluster)[0]
    if len(bg) > 15000:
        bg = np.sort(np.random.default_rng(0).choice(bg, 15000, replace=False))
    show = np.concatenate([bg, np.nonzero(in_cluster)[0]])
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.4))
    boxes = grasp_boxes(res.grasp, hand) if res.grasp is not None else []
    T = None if res.grasp is None else res.grasp.detach().cpu().double().numpy()
    for ax, (a, b), name in zip(axes, ((0, 1), (0, 2)), ("from above", "from the side"), strict=True):
        order = show if a == 0 and b == 1 else show[np.argsort(P[show, 1])[::-1]]     # side: far (+y) first
        ax.scatter(P[order, a], P[order, b], c=col[order], s=np.where(in_cluster[order], 2.0, 0.5), marker=".",
                   linewidths=0)
        for B, s in boxes:
            for e in _box_edges(B, s):
                ax.plot(e[:, a], e[:, b], color="black", lw=1.0)
        if T is not None:
            for k, c in enumerate(("red", "green", "blue")):
                tip = T[:3, 3] + 0.05 * T[:3, k]
                ax.plot([T[a, 3], tip[a]], [T[b, 3], tip[b]], color=c, lw=2)
        if path_xyz is not None:
            ax.plot(path_xyz[:, a], path_xyz[:, b], color="tab:blue", lw=1, ls="--", label="tool path")
            ax.legend(loc="upper right", fontsize=8)
        if res.target_cluster >= 0:
            c = run_.segmentation.clusters[res.target_cluster].cloud.points.double().numpy()
            lo, hi = c.min(0) - 0.12, c.max(0) + 0.12
            if path_xyz is not None:
                lo, hi = np.minimum(lo, path_xyz.min(0) - 0.02), np.maximum(hi, path_xyz.max(0) + 0.02)
            ax.set_xlim(lo[a], hi[a])
            ax.set_ylim(lo[b], hi[b])
        ax.set_aspect("equal")
        ax.set_xlabel("xyz"[a] + " [m]")
        ax.set_ylabel("xyz"[b] + " [m]")
        ax.set_title(name)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return write_bytes(path, buf.getvalue())


def write_grasp_files(out: Path, run_: SceneRun, segmenter: BishSegmenter, res: TaskResult, hand: HandCfg,
                      path_xyz: np.ndarray | None, recording: Path | None, title: str,
                      mcap_metadata: dict | None = None) -> dict[str, Path]:
    """``grasp.png`` and (with ``recording``) ``grasp.mcap`` into ``out``, all or none (staged, then renamed)."""
    def write(stage: Path) -> dict[str, Path]:
        staged = {"png": grasp_picture(stage / "grasp.png", run_, res, hand, path_xyz, title)}
        if recording is not None:
            derived = {"fused": run_.surfels, "clusters": run_.segmentation, "parts": part_clouds(run_, segmenter)}
            if res.planned:
                derived["grasp"] = {"pose": res.grasp, "boxes": grasp_boxes(res.grasp, hand), "path": path_xyz,
                                    "trajectory": res.trajectory}
            staged["mcap"] = append_derived(recording, stage / "grasp.mcap", derived, metadata=mcap_metadata)
        return staged

    return publish_staged(out, write)


# ----------------------------------------------------------------------------------------------------------------
# The command
# ----------------------------------------------------------------------------------------------------------------

def run(cfg: GraspCfg) -> dict:
    """Run ``bishtorch grasp`` with typed settings; returns what is written to ``result.json``.

    Raises:
        RecordingError, SceneError, ConfigError, TaskError: bad input (nothing written).
    """
    from bishtorch.data.procedural import CATEGORIES
    from bishtorch.device import resolve_device
    from bishtorch.provenance import versions, write_json
    from bishtorch.robot.kinematics import Robot

    t_all = time.perf_counter()
    sec: dict[str, float] = {}
    if not cfg.recording:
        raise ConfigError("no recording given: bishtorch grasp REC.mcap category=NAME part=NAME [key=value ...]")
    if not cfg.category or cfg.part is None or cfg.part == "":
        raise ConfigError("need category=NAME and part=NAME (e.g. category=jug part=handle)")
    if cfg.category in CATEGORIES:                       # the procedural names: check before any work
        part_index(cfg.category, cfg.part)
    path = Path(cfg.recording)
    out = Path(cfg.out) if cfg.out else Path("outputs") / "grasp" / path.stem
    device = resolve_device(cfg.device)
    rec, scan, cam = read_scan(cfg, sec)
    q_scan = start_configuration(scan, str(path))      # the recording's errors before the bank's work
    fused = fuse_and_cluster(scan, cam, cfg.pipeline)
    segmenter, bank_info = bank_segmenter(cfg, device, sec)
    part_index(cfg.category, cfg.part, {c: tuple(n) for c, n in segmenter.bank.label_names.items()})
    res_scene = segment_scan(scan, cam, segmenter, cfg.pipeline, fused)
    sec.update(res_scene.seconds)
    clusters = cluster_records(res_scene, segmenter, _ground_truth(rec.metadata) if rec.has_ground_truth else None)
    robot = Robot.load(dtype=torch.float32)
    task, _ = plan_scene_grasp(res_scene, scan, cam, segmenter, cfg.category, cfg.part, cfg.occupancy, cfg.task,
                               q_scan, robot)
    for k in ("occupancy", "grasp_planning", "world", "motion_planning"):
        if k in task.seconds:
            sec[k] = task.seconds[k]
    xyz = tool_path(robot, task.trajectory)
    record = grasp_record(task, xyz)
    truth = None
    if rec.has_ground_truth and task.planned:
        gt = _ground_truth(rec.metadata)
        k_part = task.part
        truth = evaluate_grasp(task.grasp.to(res_scene.surfels.points.dtype), res_scene.surfels, cfg.category, k_part,
                               cfg.task.hand, {i: v["category"] for i, v in gt.items()})
    t = time.perf_counter()
    verdict = (f"grasp planned on {cfg.category} {task.part_name} (cluster {task.target_cluster})" if task.planned
               else f"failed: {task.cause}")
    files = write_grasp_files(out, res_scene, segmenter, task, cfg.task.hand, xyz, path,
                              f"{path.name}: {cfg.category} by its {task.part_name}: {verdict}",
                              {"grasped_by": "bishtorch grasp", "grasped_from": str(path),
                               "grasp_request": f"{cfg.category}/{task.part_name}"})
    sec["write"] = time.perf_counter() - t
    sec["total"] = time.perf_counter() - t_all
    result = {
        **{k: record[k] for k in ("status", "cause", "message")},
        "recording": str(path), "frames": len(scan), "camera": dataclasses.asdict(cam),
        "request": {"category": cfg.category, "part": task.part_name, "part_index": task.part},
        "grasp": record, "ground_truth": truth, "map_points": len(res_scene.surfels), "clusters": clusters,
        "bank": bank_info, "seconds": sec, "device": str(device),
        "task": task.to_dict(),
        "settings": {"pipeline": dataclasses.asdict(cfg.pipeline), "occupancy": dataclasses.asdict(cfg.occupancy),
                     "task": dataclasses.asdict(cfg.task), "data": dataclasses.asdict(cfg.data)},
        "versions": versions(),
        "files": [str(p) for p in files.values()] + [str(out / "result.json")],
    }
    write_json(out / "result.json", result)
    return result


def _usage() -> str:
    return ("usage: bishtorch grasp REC.mcap category=NAME part=NAME [out=DIR] [key=value ...]\n"
            "  e.g. bishtorch grasp outputs/demo/scan.mcap category=cup part=handle out=/tmp/grasp\n"
            "  settings: configs/grasp.yaml (configs/scene.yaml + occupancy.*, task.*)\n"
            "  exit codes: 0 grasp planned, 1 task failure (its cause), 2 bad input")


def main(argv: list[str]) -> int:
    from hydra.errors import HydraException

    from bishtorch.cli.hydra_compose import compose

    if any(a in ("-h", "--help") for a in argv):
        print(_usage())
        return 0
    args = recording_args(argv, "grasp", "REC.mcap category=NAME part=NAME [key=value ...]")
    if args is None:
        return 2
    try:
        d = compose("grasp", args[1])
        d["recording"] = args[0]
        if d.get("part") is not None:
            d["part"] = str(d["part"])
        cfg = build(GraspCfg, d)
        result = run(cfg)
    except (ConfigError, RecordingError, SceneError, TaskError, BankMismatchError, FileNotFoundError,
            HydraException, RuntimeError) as e:
        print(f"bishtorch grasp: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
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
