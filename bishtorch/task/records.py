"""JSON-ready records of a segmented scene and of a planned grasp (``result.json``, the demo's ``summary.json``),
and what the records need from the scan and the robot (start configuration, tool path, the hand's boxes)."""

import hashlib
import json
import math

import numpy as np
import torch

from bishtorch.grasp import HandCfg
from bishtorch.io.recording import RecordingError
from bishtorch.pipeline.segmenter import BishSegmenter
from bishtorch.sensor.frames import Scan
from bishtorch.structures import SurfelCloud
from bishtorch.task.flow import SceneResult
from bishtorch.task.grasping import TaskResult

__all__ = ["ground_truth", "cluster_records", "part_clouds", "start_configuration", "grasp_boxes", "tool_path",
           "grasp_record"]


def _margin(scores: torch.Tensor) -> float:
    """Relative margin ``(s2 - s1) / s2`` of the two smallest scores (0: a tie; 1: one category only)."""
    s = torch.sort(scores.detach().double().cpu()).values
    if len(s) < 2 or not math.isfinite(float(s[0])):
        return 1.0 if len(s) == 1 else 0.0
    s1, s2 = float(s[0]), float(s[1])
    if not math.isfinite(s2):
        return 1.0
    return 0.0 if s2 <= 0 else (s2 - s1) / s2


def ground_truth(metadata: dict) -> dict[int, dict]:
    """``object_id -> {name, category}`` from the recording's ``scene_objects`` metadata (simulated scans)."""
    try:
        objs = json.loads(metadata.get("bishtorch", {}).get("scene_objects", "[]"))
        return {int(o["object_id"]): {"name": str(o["name"]), "category": str(o["category"])} for o in objs}
    except (ValueError, KeyError, TypeError):
        return {}


def cluster_records(run_: SceneResult, segmenter: BishSegmenter, truth: dict[int, dict] | None = None) -> list[dict]:
    """One JSON-ready record per cluster (``result.json``, the demo's ``summary.json``)."""
    bank = segmenter.bank
    out = []
    for r, cl in zip(run_.clusters, run_.segmentation.clusters, strict=True):
        labels = r.labels.cpu()
        names = bank.label_names[r.category]
        counts = {names[k] if 0 <= k < len(names) else "none": int((labels == k).sum())
                  for k in sorted(set(labels.tolist()))}
        pts = cl.cloud.points.double()
        rec = {
            "index": r.index, "name": r.cloud.name, "points": len(cl),
            "centroid": [round(float(v), 5) for v in pts.mean(0)],
            "extent": [round(float(v), 5) for v in pts.amax(0) - pts.amin(0)],
            "category": r.category,
            "scores": {c: float(s) for c, s in zip(bank.categories, r.scores.cpu().tolist(), strict=True)},
            "confidence": _margin(r.scores),
            "views_kept": int(r.views.sum()), "views": torch.nonzero(r.views.cpu()).flatten().tolist(),
            "filter_fallback": r.fallback,
            "part_points": counts,
            "labels_sha256": hashlib.sha256(labels.to(torch.int64).numpy().tobytes()).hexdigest()[:16],
            "seconds": {k: float(v) for k, v in r.seconds.items()},
        }
        if truth is not None and cl.object_id >= 1:
            gt = truth.get(cl.object_id, {})
            t = {"object_id": cl.object_id, "purity": cl.purity, **gt}
            if gt.get("category") == r.category:
                known = cl.cloud.labels.cpu() >= 0
                t["point_accuracy"] = (float((labels[known] == cl.cloud.labels.cpu()[known]).float().mean())
                                       if bool(known.any()) else None)
            t["category_correct"] = gt.get("category") == r.category if gt else None
            rec["truth"] = t
        out.append(rec)
    return out


def part_clouds(run_: SceneResult, segmenter: BishSegmenter) -> list[SurfelCloud]:
    """The segmented clusters as clouds (labels = predicted parts), the ``parts`` derived data."""
    return [SurfelCloud(r.cloud.name, r.category, r.cloud.points.cpu(), r.cloud.normals.cpu(), r.cloud.radii.cpu(),
                        r.labels.cpu(), tuple(segmenter.bank.label_names[r.category])) for r in run_.clusters]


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
