"""The orchestration on a scan recording: what ``bishtorch segment-scene`` and ``bishtorch grasp`` run.

:func:`segment_recording` reads the MCAP recording (:func:`~bishtorch.io.recording.read_recording`), fuses and
clusters its frames, loads (or builds and caches) the BiSH-PA bank of the labelled dataset, segments every cluster
(:func:`~bishtorch.task.flow.segment_scan`) and writes ``segmented.ply``, ``scene.png``, ``segmented.mcap`` and
``result.json``; :func:`grasp_recording` goes on with the grasp and motion stages
(:func:`~bishtorch.task.grasping.grasp_scene`) and writes ``grasp.png``, ``grasp.mcap`` and ``result.json``. Each
file is complete or not at all (staged, then renamed; ``result.json`` last). The recording's errors come before
the bank's work.
"""

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from bishtorch.config.convert import ConfigError
from bishtorch.data.dataset import DataCfg
from bishtorch.data.procedural import CATEGORIES
from bishtorch.io.recording import Recording, read_recording, recording_to_scan
from bishtorch.perception.occupancy import OccupancyCfg
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.provenance import versions, write_json
from bishtorch.robot.kinematics import Robot
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import Scan, SceneError
from bishtorch.task.bank import segmenter_for
from bishtorch.task.flow import SceneStagesCfg, fuse_and_cluster, segment_scan
from bishtorch.task.grasping import evaluate_grasp, grasp_scene, part_index
from bishtorch.task.outputs import write_grasp_files, write_scene_files
from bishtorch.task.records import cluster_records, grasp_record, ground_truth, start_configuration, tool_path
from bishtorch.task.settings import TaskCfg

__all__ = ["BankSource", "read_scan", "load_segmenter", "segment_recording", "grasp_recording"]


@dataclass(frozen=True)
class BankSource:
    """Where the BiSH-PA bank comes from: the labelled dataset, the segmenter's settings, the cache folder
    (``None``: ``<data.cache_dir or $BISHTORCH_CACHE or .cache>/banks``) and whether to show progress bars."""

    data: DataCfg
    segmenter: SegmenterCfg
    cache: str | None = None
    progress: bool = True


def read_scan(path: Path, pose_tolerance_ns: int, sec: dict[str, float]) -> tuple[Recording, Scan, CameraCfg]:
    """Read and validate a recording -> ``(recording, Scan, camera)``; its time goes to ``sec["read"]``."""
    t = time.perf_counter()
    rec = read_recording(Path(path), pose_tolerance_ns=pose_tolerance_ns)
    scan, cam = recording_to_scan(rec, joint_tolerance_ns=pose_tolerance_ns)
    sec["read"] = time.perf_counter() - t
    return rec, scan, cam


def load_segmenter(bank: BankSource, device, sec: dict[str, float], category: str | None = None
                   ) -> tuple[BishSegmenter, dict]:
    """The segmenter of ``bank`` (loaded or built, :func:`~bishtorch.task.bank.segmenter_for`; time in
    ``sec["bank"]``).

    Raises:
        ConfigError: ``category`` is set and not a category of the bank.
    """
    t = time.perf_counter()
    segmenter, bank_info = segmenter_for(bank.data, bank.segmenter, device, bank.cache, bank.progress)
    sec["bank"] = time.perf_counter() - t
    if category is not None and category not in segmenter.bank.categories:
        raise ConfigError(f"category={category!r} is not a category of the bank; it has: "
                          f"{', '.join(segmenter.bank.categories)}")
    return segmenter, bank_info


def _truth(rec: Recording) -> dict[int, dict] | None:
    return ground_truth(rec.metadata) if rec.has_ground_truth else None


def segment_recording(recording: str | Path, out: str | Path, bank: BankSource, stages: SceneStagesCfg,
                      device: torch.device, category: str | None = None, pose_tolerance_ns: int = 0,
                      settings: dict | None = None) -> dict:
    """``bishtorch segment-scene``: segment the objects of a recording, write its files; returns ``result.json``.

    Args:
        recording: the ``.mcap`` file; out: the output folder.
        bank: the labelled dataset's bank; stages: fusion, clusters, viewpoint filter.
        device: where BiSH-PA runs.
        category: report the clusters of this category, the most confident first (confidence = the relative
            margin between the best and second-best category scores).
        pose_tolerance_ns: a ``/tf`` transform (or ``/joint_states`` message) serves a frame within this time.
        settings: the run's settings, recorded as they are in ``result.json``.

    Raises:
        RecordingError, SceneError, ConfigError: bad recording, no cluster, unknown category / no cluster of it.
    """
    t_all = time.perf_counter()
    sec: dict[str, float] = {}
    path, out = Path(recording), Path(out)
    rec, scan, cam = read_scan(path, pose_tolerance_ns, sec)
    fused = fuse_and_cluster(scan, cam, stages)               # the recording's errors before the bank's work
    segmenter, bank_info = load_segmenter(bank, device, sec, category)
    res = segment_scan(scan, cam, segmenter, stages, fused)
    sec.update(res.seconds)
    clusters = cluster_records(res, segmenter, _truth(rec))
    selected = None
    if category is not None:
        selected = sorted((c for c in clusters if c["category"] == category), key=lambda c: -c["confidence"])
        if not selected:
            got = ", ".join(f"{c['name']}: {c['category']}" for c in clusters)
            raise SceneError(f"no cluster of category {category!r} among the {len(clusters)} clusters of "
                             f"{path} ({got})")
        selected = [c["index"] for c in selected]
    t = time.perf_counter()
    title = f"{path.name}: {len(clusters)} clusters, " + ", ".join(f"{c['name']} {c['category']}" for c in clusters)
    files = write_scene_files(out, {"png": "scene.png", "ply": "segmented.ply", "mcap": "segmented.mcap"}, res,
                              segmenter, cam, scan.poses, path, title,
                              {"segmented_by": "bishtorch segment-scene", "segmented_from": str(path)})
    sec["write"] = time.perf_counter() - t
    sec["total"] = time.perf_counter() - t_all
    result = {
        "recording": str(path), "frames": len(scan), "camera": dataclasses.asdict(cam),
        "ground_truth": rec.has_ground_truth, "map_points": len(res.surfels),
        "plane": [float(v) for v in res.segmentation.plane.tolist()],
        "category": category, "selected": selected, "clusters": clusters, "bank": bank_info,
        "seconds": sec, "device": str(device), "settings": dict(settings or {}), "versions": versions(),
        "files": [str(p) for p in files.values()] + [str(out / "result.json")],
    }
    write_json(out / "result.json", result)
    return result


def grasp_recording(recording: str | Path, out: str | Path, bank: BankSource, stages: SceneStagesCfg,
                    device: torch.device, category: str, part: str, occupancy: OccupancyCfg, task: TaskCfg,
                    pose_tolerance_ns: int = 0, settings: dict | None = None) -> dict:
    """``bishtorch grasp``: segment a recording as :func:`segment_recording`, then plan "grasp the ``category``
    by its ``part``" from the last scan configuration; writes the files and returns ``result.json``. The task sees
    only what the pipeline sees; a recording with ground truth adds the check of the chosen grasp against it
    (``ground_truth``, never used for planning).

    Raises:
        RecordingError, SceneError, ConfigError, TaskError: bad input (nothing written).
    """
    t_all = time.perf_counter()
    sec: dict[str, float] = {}
    if not category or part is None or part == "":
        raise ConfigError("need category=NAME and part=NAME (e.g. category=jug part=handle)")
    if category in CATEGORIES:                       # the procedural names: check before any work
        part_index(category, part)
    path, out = Path(recording), Path(out)
    rec, scan, cam = read_scan(path, pose_tolerance_ns, sec)
    q_scan = start_configuration(scan, str(path))      # the recording's errors before the bank's work
    fused = fuse_and_cluster(scan, cam, stages)
    segmenter, bank_info = load_segmenter(bank, device, sec, category)
    names = {c: tuple(n) for c, n in segmenter.bank.label_names.items()}
    part_index(category, part, names)
    res_scene = segment_scan(scan, cam, segmenter, stages, fused)
    sec.update(res_scene.seconds)
    clusters = cluster_records(res_scene, segmenter, _truth(rec))
    robot = Robot.load(dtype=torch.float32)
    res = grasp_scene(res_scene, cam, category, part, occupancy, task, q_scan, robot, names)
    for k in ("occupancy", "grasp_planning", "world", "motion_planning"):
        if k in res.seconds:
            sec[k] = res.seconds[k]
    xyz = tool_path(robot, res.trajectory)
    record = grasp_record(res, xyz)
    truth = None
    if rec.has_ground_truth and res.planned:
        gt = ground_truth(rec.metadata)
        truth = evaluate_grasp(res.grasp.to(res_scene.surfels.points.dtype), res_scene.surfels, category, res.part,
                               task.hand, {i: v["category"] for i, v in gt.items()})
    t = time.perf_counter()
    verdict = (f"grasp planned on {category} {res.part_name} (cluster {res.target_cluster})" if res.planned
               else f"failed: {res.cause}")
    files = write_grasp_files(out, res_scene, segmenter, res, task.hand, xyz, path,
                              f"{path.name}: {category} by its {res.part_name}: {verdict}",
                              {"grasped_by": "bishtorch grasp", "grasped_from": str(path),
                               "grasp_request": f"{category}/{res.part_name}"})
    sec["write"] = time.perf_counter() - t
    sec["total"] = time.perf_counter() - t_all
    result = {
        **{k: record[k] for k in ("status", "cause", "message")},
        "recording": str(path), "frames": len(scan), "camera": dataclasses.asdict(cam),
        "request": {"category": category, "part": res.part_name, "part_index": res.part},
        "grasp": record, "ground_truth": truth, "map_points": len(res_scene.surfels), "clusters": clusters,
        "bank": bank_info, "seconds": sec, "device": str(device),
        "task": res.to_dict(), "settings": dict(settings or {}), "versions": versions(),
        "files": [str(p) for p in files.values()] + [str(out / "result.json")],
    }
    write_json(out / "result.json", result)
    return result
