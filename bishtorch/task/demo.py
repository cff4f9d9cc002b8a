"""The demo (``bishtorch demo``): the main job on the embedded default (procedural objects, no download).

Generates a small part-labelled dataset, holds one object out, builds the BiSH-PA image bank from the others,
renders the held-out object from the virtual views, categorizes and segments it, and writes under ``out_dir``:
``silhouettes.png`` and ``labels.png`` (its views), ``segmentation.png`` (ground truth beside the transferred
labels, per view), ``cloud.ply`` and ``cloud_predicted.ply`` (points coloured by part) and ``summary.json``.

Then (``scene.enabled``, the default) the scene part: two procedural objects that are not in the bank (other shape
seeds) are placed on the table and scanned along the default scan path (``configs/scan/default.yaml``, 8 poses per
arc: 16 poses) by the Astra-S-like camera at half resolution (320 x 240, same field of view), with the depth
noise; the scan is written as an MCAP recording and read back (the input of the rest, as ``bishtorch
segment-scene`` reads it), TSDF-fused, the table plane removed, the objects clustered, and every cluster
categorized and segmented by the viewpoint-aware BiSH-PA against the bank of all the dataset's objects (cached,
so that ``segment-scene`` reuses it). Writes ``scene.png``, ``scene_segmented.ply``, ``scan.mcap`` (the recording
with the derived data: fused map, clusters, parts) and the per-phase seconds under ``summary["scene"]``.
``bishtorch segment-scene outputs/demo/scan.mcap`` gives the same clusters and labels.

Then (``scene.grasp.enabled``, the default) the part-based grasping task on the demo scene, as ``bishtorch grasp``
runs it on a recording (:mod:`bishtorch.cli.grasp`: occupancy grid of the scan, the start configuration at the
last scan pose, grasps on the ``scene.grasp.part`` of the most confident ``scene.grasp.category`` cluster, IK and
a collision-free motion): writes ``grasp.png`` and its outcome and per-phase seconds under
``summary["scene"]["grasp"]``; a task failure is reported with its cause, never raised.
"""

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from bishtorch import viz
from bishtorch.config.convert import ConfigError
from bishtorch.data.dataset import DataCfg, ObjectDataset
from bishtorch.data.procedural import make_object
from bishtorch.io.clouds import write_point_cloud
from bishtorch.io.recording import RecordingError, read_recording, recording_to_scan, write_recording
from bishtorch.perception.occupancy import OccupancyCfg
from bishtorch.pipeline.render import label_images
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.provenance import write_bytes
from bishtorch.robot.kinematics import Robot
from bishtorch.scene.scan import simulate_scan
from bishtorch.scene.scan_path import ScanPathCfg, make_scan_path
from bishtorch.scene.tabletop import make_scene
from bishtorch.task.bank import bank_cache_path, bank_without, build_bank
from bishtorch.task.flow import ScenePipelineCfg, SceneResult, segment_scan
from bishtorch.task.grasping import TaskError, evaluate_grasp, grasp_scene
from bishtorch.task.outputs import write_grasp_files, write_scene_files
from bishtorch.task.records import cluster_records, grasp_record, ground_truth, start_configuration, tool_path
from bishtorch.task.settings import TaskCfg

__all__ = ["DemoScene", "GraspRequest", "run_demo"]


@dataclass(frozen=True)
class DemoScene:
    """The demo's scene: procedural objects of ``objects`` (object ``i`` has shape seed ``object_seed + i``) placed
    with ``placement_seed``, scanned along ``scan`` with ``noise_seed``, processed with ``pipeline`` (its camera,
    noise and capture times included)."""

    objects: tuple[str, ...]
    object_seed: int
    placement_seed: int
    noise_seed: int
    scan: ScanPathCfg
    pipeline: ScenePipelineCfg


@dataclass(frozen=True)
class GraspRequest:
    """"Grasp the ``category`` by its ``part``", with the occupancy grid's and the task's settings."""

    category: str
    part: str
    occupancy: OccupancyCfg
    task: TaskCfg


def run_demo(data: DataCfg, seg_cfg: SegmenterCfg, out_dir: str | Path, device: torch.device,
             holdout: str | None = None, scene: DemoScene | None = None, grasp: GraspRequest | None = None) -> dict:
    """Run the demo (module docstring): ``data`` the labelled objects, ``seg_cfg`` BiSH-PA's settings, ``holdout``
    the held-out object (``None``: the first), ``scene`` the scene part (``None`` = none), ``grasp`` the task on
    the scene (``None`` = none); returns the summary written to ``out_dir/summary.json``.

    Raises:
        ConfigError: no object named ``holdout``, a bad scan path or scene objects.
    """
    out = os.path.abspath(out_dir)
    t0 = time.perf_counter()
    dataset = ObjectDataset.from_cfg(data, progress=True)
    names = dataset.names
    holdout = holdout or names[0]
    if holdout not in names:
        raise ConfigError(f"holdout: no object named {holdout!r}; objects: {', '.join(names)}")
    i = names.index(holdout)
    cloud = dataset.cloud(i).to(device)
    bank_clouds = [dataset.cloud(j).to(device) for j in range(len(dataset)) if j != i]
    with_scene = scene is not None
    t_bank = time.perf_counter()
    if with_scene:   # one bank of all objects (for the scene); the held-out object's is that bank without it
        full_bank, dist = build_bank([dataset.cloud(j).to(device) for j in range(len(dataset))], seg_cfg, True)
        segmenter = BishSegmenter(bank_without(full_bank, dist, [holdout], seg_cfg.bank), seg_cfg)
    else:
        segmenter = BishSegmenter.build(bank_clouds, seg_cfg, progress=True)
    t_bank = time.perf_counter() - t_bank
    t_pred = time.perf_counter()
    test = segmenter.render_test([cloud])
    entry, scores = segmenter.categorize_turns(test)
    scores = scores[0]
    c = int(scores.argmin())
    pred = segmenter.segment_views(cloud, test, int(entry[0]), c)
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    t_pred = time.perf_counter() - t_pred
    category_ok = pred.category == cloud.category
    accuracy = float((pred.labels == cloud.labels).float().mean()) if category_ok else None
    accuracy_voted = float((pred.labels_voted == cloud.labels).float().mean()) if category_ok else None

    index = test.index[0]                                          # [V, H, W]
    gt = label_images(test.index, cloud.labels[None])[0]           # [V, H, W]
    predicted = label_images(test.index, pred.labels[None])[0]
    ncols = 8 if index.shape[0] % 8 == 0 else 6
    os.makedirs(out, exist_ok=True)                                # only now: a failure before writes nothing
    sil_png = viz.write_png(os.path.join(out, "silhouettes.png"), viz.put_title(
        viz.image_grid(viz.silhouette_image(index.cpu().numpy() >= 0), ncols), f"{holdout}: silhouettes"))
    lab_png = viz.write_png(os.path.join(out, "labels.png"), viz.put_title(
        viz.image_grid(viz.colorize_labels(gt.cpu().numpy()), ncols),
        f"{holdout}: ground-truth part labels ({', '.join(cloud.label_names)})"))
    seg_png = viz.write_png(os.path.join(out, "segmentation.png"), _segmentation_picture(
        gt.cpu().numpy(), predicted.cpu().numpy(), holdout, pred.category, accuracy))
    colors = viz.PALETTE[cloud.labels.cpu().numpy() % len(viz.PALETTE)]
    ply = write_point_cloud(os.path.join(out, "cloud.ply"), cloud.points.cpu().numpy(), colors,
                            cloud.normals.cpu().numpy())
    pred_colors = viz.colorize_labels(pred.labels.cpu().numpy()[None])[0]
    ply_pred = write_point_cloud(os.path.join(out, "cloud_predicted.ply"), cloud.points.cpu().numpy(),
                                 pred_colors, cloud.normals.cpu().numpy())
    visible = torch.zeros(len(cloud), dtype=torch.bool, device=index.device)
    visible[index[index >= 0]] = True
    summary = {
        "holdout": holdout,
        "category": cloud.category,
        "dataset": {"source": data.source, "objects": len(dataset), "categories": dataset.categories},
        "points": len(cloud),
        "predicted_category": pred.category,
        "category_correct": category_ok,
        "category_scores": {n: float(v) for n, v in zip(segmenter.bank.categories, scores.tolist(), strict=True)},
        "point_accuracy": accuracy,
        "point_accuracy_before_fusion": accuracy_voted,
        "bank_objects": len(bank_clouds),
        "bank_images": int(segmenter.bank.labels.shape[0]),
        "prototypes": {segmenter.bank.categories[k]: [segmenter.bank.object_names[o] for o in ps]
                       for k, ps in enumerate(segmenter.bank.prototypes)},
        "mode": seg_cfg.bish.mode,
        "fusion": seg_cfg.bish.fusion,
        "views": int(index.shape[0]),
        "image_size": list(index.shape[1:]),
        "visible_point_fraction": float(visible.float().mean()),
        "foreground_pixels_per_view": float((index >= 0).sum(dim=(1, 2)).float().mean()),
        "bank_build_seconds": t_bank,
        "predict_seconds": t_pred,
        "total_seconds": time.perf_counter() - t0,
        "device": str(device),
        "files": [str(p) for p in (sil_png, lab_png, seg_png, ply, ply_pred)],
    }
    if with_scene:
        summary["scene"] = _scene_part(data, scene, BishSegmenter(full_bank, seg_cfg), seg_cfg, out, grasp)
        summary["files"] += summary["scene"]["files"]
        summary["total_seconds"] = time.perf_counter() - t0
    write_bytes(Path(out) / "summary.json", json.dumps(summary, indent=1).encode())
    return summary


def _scene_part(data: DataCfg, sc: DemoScene, segmenter: BishSegmenter, seg_cfg: SegmenterCfg, out: str,
                grasp: GraspRequest | None = None) -> dict:
    """Scan a two-object scene, record it, read it back, fuse, cluster, segment; write the scene files; then
    (``grasp`` enabled) the grasping task on it."""
    sec: dict[str, float] = {}
    t = time.perf_counter()
    bank_path = segmenter.save(bank_cache_path(data, seg_cfg))      # for segment-scene
    sec["bank_save"] = time.perf_counter() - t
    t = time.perf_counter()
    try:
        path = make_scan_path(sc.scan)
    except RuntimeError as e:
        raise ConfigError(f"scene.scan: {e}") from None
    sec["scan_path"] = time.perf_counter() - t
    try:
        objects = [make_object(c, sc.object_seed + i, f"scene_{c}_s{sc.object_seed + i}")
                   for i, c in enumerate(sc.objects)]
        scene = make_scene(objects, sc.placement_seed)
    except ValueError as e:
        raise ConfigError(f"scene.objects: {e}") from None
    cam = sc.pipeline.camera
    t = time.perf_counter()
    p = sc.pipeline
    scan = simulate_scan(scene, path, cam, p.noise, sc.noise_seed, p.joint_speed, p.dwell_s)
    sec["simulate"] = time.perf_counter() - t
    t = time.perf_counter()
    start_ns = 1_000_000_000
    truth = [{"object_id": o.object_id, "name": o.mesh.name, "category": o.category} for o in scene.objects]
    raw = Path(out) / ".scan.raw.mcap"
    try:
        write_recording(raw, scan.frames, None, cam, joint_states=scan.q,
                        times=(scan.times * 1e9).round().long() + start_ns,
                        metadata={"scan_start_ns": str(start_ns), "noisy": str(scan.noisy).lower(),
                                  "noise_seed": str(scan.seed), "scene_objects": json.dumps(truth),
                                  "source": "bishtorch demo"})
        rec = read_recording(raw)
        scan_r, cam_r = recording_to_scan(rec)                            # what segment-scene reads
        sec["record"] = time.perf_counter() - t
        res = segment_scan(scan_r, cam_r, segmenter, sc.pipeline)
        sec.update(res.seconds)
        clusters = cluster_records(res, segmenter, ground_truth(rec.metadata))
        t = time.perf_counter()
        title = (f"demo scene ({', '.join(o['name'] for o in truth)}): {len(clusters)} clusters, "
                 + ", ".join(f"{c['name']} {c['category']}" for c in clusters))
        files = write_scene_files(Path(out), {"png": "scene.png", "ply": "scene_segmented.ply", "mcap": "scan.mcap"},
                                  res, segmenter, cam_r, scan_r.poses, raw, title,
                                  {"segmented_by": "bishtorch demo"})
        sec["write"] = time.perf_counter() - t
        grasp_result = (_grasp_part(grasp, res, scan_r, cam_r, segmenter, rec.metadata, out, raw)
                        if grasp is not None else None)
    finally:
        raw.unlink(missing_ok=True)
    result = {
        "objects": truth, "camera": dataclasses.asdict(cam), "poses": len(path), "map_points": len(res.surfels),
        "clusters": clusters, "seconds": sec, "total_seconds": sum(sec.values()), "bank": str(bank_path),
        "recording": str(files["mcap"]), "files": [str(files[k]) for k in ("png", "ply", "mcap")],
    }
    if grasp_result is not None:
        result["grasp"] = grasp_result
        result["files"] += grasp_result["files"]
    return result


def _grasp_part(gc: GraspRequest, res: SceneResult, scan, cam, segmenter: BishSegmenter, metadata: dict, out: str,
                recording: Path) -> dict:
    """The grasping task on the demo scene (``bishtorch grasp``'s steps: ``grasp.png`` and ``grasp.mcap``, the
    scan ``recording`` with the derived data, the grasp and the path); a failure is reported, not raised."""
    t0 = time.perf_counter()
    try:
        q_scan = start_configuration(scan, "the demo scan")
        robot = Robot.load(dtype=torch.float32)
        names = {c: tuple(n) for c, n in segmenter.bank.label_names.items()}
        task = grasp_scene(res, cam, gc.category, gc.part, gc.occupancy, gc.task, q_scan, robot, names)
    except (RecordingError, TaskError) as e:
        return {"status": "error", "cause": None, "message": " ".join(str(e).split()), "files": [],
                "seconds": {"total": time.perf_counter() - t0}}
    xyz = tool_path(robot, task.trajectory)
    record = grasp_record(task, xyz)
    if task.planned:
        gt = {i: v["category"] for i, v in ground_truth(metadata).items()}
        record["ground_truth"] = evaluate_grasp(task.grasp.to(res.surfels.points.dtype), res.surfels, gc.category,
                                                task.part, gc.task.hand, gt)
    verdict = (f"planned on cluster {task.target_cluster}" if task.planned else f"failed: {task.cause}")
    t = time.perf_counter()
    files = write_grasp_files(Path(out), res, segmenter, task, gc.task.hand, xyz, recording,
                              f"demo scene: grasp the {gc.category} by its {task.part_name}: {verdict}",
                              {"segmented_by": "bishtorch demo", "task": f"{gc.category}/{task.part_name}"})
    record["seconds"]["write"] = time.perf_counter() - t
    record["seconds"]["total"] = time.perf_counter() - t0
    record["files"] = [str(files["png"]), str(files["mcap"])]
    return record


def _segmentation_picture(gt: np.ndarray, pred: np.ndarray, name: str, category: str,
                          accuracy: float | None, n_views: int = 8) -> np.ndarray:
    """Rows: ground-truth label images, transferred labels, errors (red), for ``n_views`` spread views."""
    V = gt.shape[0]
    pick = np.linspace(0, V - 1, min(n_views, V)).round().astype(int)
    err = np.where((gt[pick] >= 0) & (gt[pick] != pred[pick]), 3, np.where(gt[pick] >= 0, 7, -1))
    rows = np.concatenate([viz.colorize_labels(gt[pick]), viz.colorize_labels(pred[pick]),
                           viz.colorize_labels(err)], axis=0)
    acc = f"{100 * accuracy:.1f} % of points correct" if accuracy is not None else "wrong category"
    title = f"{name}: ground truth (top), BiSH-PA as {category} (middle), errors in red (bottom); {acc}"
    return viz.put_title(viz.image_grid(rows, len(pick)), title)
