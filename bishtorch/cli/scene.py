"""``bishtorch segment-scene REC.mcap [category=cup] [out=DIR] [overrides]``: a scan recording to segmented objects.

Reads the MCAP recording (:func:`~bishtorch.scene.recording.read_recording`), TSDF-fuses its frames, finds the
table plane and the object clusters, builds the BiSH-PA image bank of the labelled dataset (``data=``, the
procedural objects by default, as ``bishtorch demo``; cached under ``bank_cache`` or ``<cache>/banks``, keyed by
the settings) or loads it, runs the viewpoint-aware filter against the recording's camera poses, and
categorizes and segments every cluster. With ``category=NAME`` it reports the clusters predicted as ``NAME``,
the most confident first (confidence = the relative margin between the best and second-best category scores).

Writes to ``out`` (default ``outputs/segment-scene/<recording stem>``), each file complete or not at all
(staged in a temporary folder, ``result.json`` last):

- ``segmented.ply``: the fused scene, cluster points coloured by predicted part (:data:`bishtorch.viz.PALETTE`),
  the rest grey;
- ``scene.png``: the clusters coloured by predicted part with their predicted categories, seen from a scan pose
  and from above;
- ``segmented.mcap``: a copy of the recording with the derived data appended (``/map/fused``,
  ``/map/clusters``, ``/segmentation/parts``; :func:`~bishtorch.scene.recording.append_derived`);
- ``result.json``: per cluster its size, predicted category, scores, confidence, views kept and per-phase
  seconds (plus the ground truth when the recording has it), and the per-phase seconds of the whole run.

A bad recording, a scan without clusters, an unknown category or none of the clusters of the requested
category: a one-line message on stderr, exit code 2, nothing written. The settings the demo's scene part shares
with this command (:class:`SceneStagesCfg`: fusion, clusters, viewpoint filter) are in ``configs/scene.yaml``
and under ``scene.pipeline`` in ``configs/demo.yaml``; ``bishtorch segment-scene outputs/demo/scan.mcap``
reproduces the demo's scene result when both run on the same settings.
"""

import dataclasses
import hashlib
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from bishtorch.config.convert import ConfigError, build
from bishtorch.data.dataset import DataCfg, ObjectDataset
from bishtorch.pipeline.bank import BankCfg, BankMismatchError, ImageBank
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.segmenter import BishCfg, BishSegmenter, SegmenterCfg
from bishtorch.pipeline.views import ViewsCfg
from bishtorch.scene.camera import CameraCfg
from bishtorch.scene.clusters import ClusterCfg, Segmentation
from bishtorch.scene.fusion import FusionCfg, SurfelMap
from bishtorch.scene.noise import NoiseCfg
from bishtorch.scene.pipeline import ClusterResult, Scan, SceneError, extract_objects, fuse_scan, segment_clusters
from bishtorch.scene.recording import RecordingError, append_derived, read_recording, recording_to_scan
from bishtorch.scene.scan_path import ScanPathCfg
from bishtorch.scene.viewpoint_filter import ViewFilterCfg
from bishtorch.structures import SurfelCloud

__all__ = ["SceneStagesCfg", "SegmentSceneCfg", "DemoSceneCfg", "SceneRun", "bank_cache_path", "segmenter_for",
           "build_bank", "bank_without", "fuse_and_cluster", "segment_scan", "cluster_records", "write_scene_files",
           "publish_staged", "read_scan", "bank_segmenter", "run", "main"]

GREY = np.array([175, 175, 175], np.uint8)        # points outside every cluster
DARK = np.array([60, 60, 60], np.uint8)           # cluster points without a part label ("white" votes)


# ----------------------------------------------------------------------------------------------------------------
# Settings
# ----------------------------------------------------------------------------------------------------------------

@dataclass
class SceneStagesCfg:
    """The stages from frames to segmented clusters (shared by ``segment-scene`` and the demo's scene part).

    Attributes:
        fusion: TSDF fusion (as :class:`~bishtorch.scene.pipeline.ScenePipelineCfg`: labels from every other
            pixel row and column).
        clusters: table plane and Euclidean clusters.
        view_filter: viewpoint-aware filter; ``None`` = every virtual view.
    """

    fusion: FusionCfg = field(default_factory=lambda: FusionCfg(pixel_stride=2))
    clusters: ClusterCfg = field(default_factory=ClusterCfg)
    view_filter: ViewFilterCfg | None = field(default_factory=ViewFilterCfg)


@dataclass
class SegmentSceneCfg:
    """``bishtorch segment-scene`` (``configs/scene.yaml``).

    Attributes:
        recording: the ``.mcap`` file (the command's positional argument).
        category: report the clusters of this category (``None``: all clusters).
        out: output folder (``None``: ``outputs/segment-scene/<recording stem>``).
        data, views, render, bank, bish: the labelled dataset and the BiSH-PA settings, as for ``bishtorch demo``.
        pipeline: fusion, clusters, viewpoint filter.
        device: ``"cpu"``, ``"cuda"`` or ``"auto"``.
        bank_cache: folder of cached image banks (``None``: ``<data.cache_dir or $BISHTORCH_CACHE or .cache>/banks``).
        pose_tolerance_ns: a ``/tf`` transform (or ``/joint_states`` message) serves a frame within this time.
        progress: progress bars while a bank is built.
    """

    recording: str = ""
    category: str | None = None
    out: str | None = None
    data: DataCfg = field(default_factory=DataCfg)
    views: ViewsCfg = field(default_factory=ViewsCfg)
    render: RenderCfg = field(default_factory=RenderCfg)
    bank: BankCfg = field(default_factory=BankCfg)
    bish: BishCfg = field(default_factory=BishCfg)
    pipeline: SceneStagesCfg = field(default_factory=SceneStagesCfg)
    device: str = "cpu"
    bank_cache: str | None = None
    pose_tolerance_ns: int = 0
    progress: bool = True


@dataclass
class DemoSceneCfg:
    """The demo's scene part (``scene:`` in ``configs/demo.yaml``): a two-object tabletop scan, segmented.

    Attributes:
        enabled: run it.
        objects: categories of the procedural objects placed on the table (object ``i`` has shape seed
            ``object_seed + i``: not an object of the bank, whose seeds are derived from ``data.seed``).
        object_seed: first shape seed.
        placement_seed: placement on the table (:func:`~bishtorch.scene.tabletop.make_scene`).
        noise_seed: depth-noise seed.
        camera: the depth camera (``configs/camera/astra_s.yaml``), before ``camera_scale``.
        camera_scale: image size and intrinsics scaled by this (``0.5``: 320 x 240, the same field of view).
        scan: the scan path (``configs/scan/default.yaml``, fewer poses per arc in the demo).
        noise: depth noise; ``None`` = noise-free frames.
        pipeline: fusion, clusters, viewpoint filter (must equal ``segment-scene``'s to reproduce the result).
        joint_speed, dwell_s: capture-time model of :func:`~bishtorch.scene.pipeline.capture_times`.
    """

    enabled: bool = True
    objects: list[str] = field(default_factory=lambda: ["cup", "hammer"])
    object_seed: int = 1000
    placement_seed: int = 0
    noise_seed: int = 0
    camera: CameraCfg = field(default_factory=CameraCfg)
    camera_scale: float = 0.5
    scan: ScanPathCfg = field(default_factory=ScanPathCfg)
    noise: NoiseCfg | None = field(default_factory=NoiseCfg)
    pipeline: SceneStagesCfg = field(default_factory=SceneStagesCfg)
    joint_speed: float = 0.5
    dwell_s: float = 0.5

    def scaled_camera(self) -> CameraCfg:
        """``camera`` with its image size and intrinsics scaled by ``camera_scale``."""
        s, c = self.camera_scale, self.camera
        if not s > 0:
            raise ConfigError(f"scene.camera_scale must be positive, got {s}")
        w, h = round(c.width * s), round(c.height * s)
        if w < 8 or h < 8:
            raise ConfigError(f"scene.camera_scale={s} leaves a {w} x {h} px camera (need >= 8 x 8)")
        return dataclasses.replace(c, width=w, height=h, fx=c.fx * w / c.width, fy=c.fy * h / c.height,
                                   cx=c.cx * w / c.width, cy=c.cy * h / c.height)


# ----------------------------------------------------------------------------------------------------------------
# The image bank: build, cache, reuse
# ----------------------------------------------------------------------------------------------------------------

def bank_cache_path(data: DataCfg, seg: SegmenterCfg, folder: str | Path | None = None) -> Path:
    """Where the bank of ``data`` with ``seg``'s settings is cached: ``<folder>/bank-<data.name>-<key>.pt``, the key
    a hash of the data settings (cache folder excluded) and the views / render / bank settings."""
    from bishtorch.paths import cache_dir

    d = dataclasses.asdict(data)
    d.pop("cache_dir", None)
    bank = dataclasses.asdict(seg.bank)
    bank.pop("batch_clouds", None)                              # does not change the bank
    blob = json.dumps({"data": d, "views": dataclasses.asdict(seg.views), "render": dataclasses.asdict(seg.render),
                       "bank": bank}, sort_keys=True, default=str)
    key = hashlib.sha256(blob.encode()).hexdigest()[:16]
    root = Path(folder) if folder else Path(data.cache_dir or cache_dir()) / "banks"
    return root / f"bank-{data.name}-{key}.pt"


def build_bank(clouds: list[SurfelCloud], seg: SegmenterCfg, progress: bool = False
               ) -> tuple[ImageBank, list[torch.Tensor]]:
    """:meth:`ImageBank.build` that also returns the object-to-object distances it chose the prototypes from
    (so that :func:`bank_without` can choose a sub-bank's prototypes without computing them again)."""
    bank = ImageBank.build(clouds, seg.views, seg.render, seg.bank, progress, prototypes=False)
    dist = bank.object_distances(seg.bank.mode, progress)
    bank.prototypes = bank.choose_prototypes(seg.bank.k_proto, seg.bank.proto_seed, seg.bank.mode, progress,
                                             object_dist=dist)
    return bank, dist


def bank_without(bank: ImageBank, dist: list[torch.Tensor], exclude: list[str], cfg: BankCfg) -> ImageBank:
    """The bank as if built without the objects named ``exclude`` (:meth:`ImageBank.subset`), its prototypes
    chosen from the rows and columns of ``dist`` (:func:`build_bank`) that remain: the same bank, prototypes
    included, as :meth:`ImageBank.build` of the remaining clouds."""
    drop = {bank.object_names.index(n) for n in exclude}
    keep = [o for o in range(len(bank.object_names)) if o not in drop]
    sub = bank.subset(keep)
    cat = bank.object_category.cpu()
    sub_dist = []
    for name in sub.categories:
        c = bank.categories.index(name)
        objs = torch.nonzero(cat == c).flatten().tolist()
        m = torch.tensor([o not in drop for o in objs])
        sub_dist.append(dist[c][m][:, m])
    sub.prototypes = sub.choose_prototypes(cfg.k_proto, cfg.proto_seed, cfg.mode, object_dist=sub_dist)
    return sub


def segmenter_for(data: DataCfg, seg: SegmenterCfg, device: torch.device, folder: str | Path | None = None,
                  progress: bool = False) -> tuple[BishSegmenter, dict]:
    """The segmenter of the dataset ``data``: its cached bank when one matches (settings and cloud checksums),
    else a bank built and cached. Returns ``(segmenter, info)``, ``info``: path, loaded (bool), objects."""
    dataset = ObjectDataset.from_cfg(data, progress=progress)
    clouds = dataset.clouds(progress=progress)
    path = bank_cache_path(data, seg, folder)
    loaded = False
    bank = None
    if path.is_file():
        try:
            bank = ImageBank.load(path, seg.views, seg.render, seg.bank, clouds)
            loaded = True
        except BankMismatchError as e:
            print(f"bishtorch: rebuilding the image bank ({e})", file=sys.stderr)
    if bank is None:
        bank, _ = build_bank([c.to(device) for c in clouds], seg, progress)
        bank.save(path)
    bank = bank.to(device)
    return BishSegmenter(bank, seg), {"path": str(path), "loaded": loaded, "objects": len(bank.object_names),
                                      "categories": list(bank.categories)}


# ----------------------------------------------------------------------------------------------------------------
# Frames -> clusters -> parts
# ----------------------------------------------------------------------------------------------------------------

@dataclass
class SceneRun:
    """The scene stages' results: the fused map, its segmentation, one BiSH-PA result per cluster, seconds."""

    surfels: SurfelMap
    segmentation: Segmentation
    clusters: list[ClusterResult]
    seconds: dict[str, float]


def fuse_and_cluster(scan: Scan, cam: CameraCfg, stages: SceneStagesCfg) -> SceneRun:
    """TSDF fusion, table plane and clusters of one scan, timed (``fuse``, ``clusters``); no BiSH-PA yet
    (``clusters`` of the result is empty).

    Raises:
        SceneError: empty frames, frames without poses, no table, no cluster.
    """
    sec: dict[str, float] = {}
    t = time.perf_counter()
    surfels = fuse_scan(scan, cam, stages.fusion)
    sec["fuse"] = time.perf_counter() - t
    t = time.perf_counter()
    seg = extract_objects(surfels, stages.clusters)
    sec["clusters"] = time.perf_counter() - t
    return SceneRun(surfels, seg, [], sec)


def segment_scan(scan: Scan, cam: CameraCfg, segmenter: BishSegmenter, stages: SceneStagesCfg,
                 fused: SceneRun | None = None) -> SceneRun:
    """Fuse, cluster (or take ``fused``, from :func:`fuse_and_cluster`), then filter the views of and segment
    every cluster (:mod:`bishtorch.scene.pipeline`), timed per phase (``fuse``, ``clusters``, ``bish``).

    Raises:
        SceneError: empty frames, no table, no cluster, a cluster BiSH-PA cannot take.
    """
    fused = fuse_and_cluster(scan, cam, stages) if fused is None else fused
    sec = dict(fused.seconds)
    t = time.perf_counter()
    try:
        res = segment_clusters(fused.segmentation, fused.surfels, scan.poses, segmenter, stages.view_filter)
    except SceneError:
        raise
    except ValueError as e:                     # e.g. a cloud the renderer refuses
        raise SceneError(str(e)) from e
    sec["bish"] = time.perf_counter() - t
    return SceneRun(fused.surfels, fused.segmentation, res, sec)


def _margin(scores: torch.Tensor) -> float:
    """Relative margin ``(s2 - s1) / s2`` of the two smallest scores (0: a tie; 1: one category only)."""
    s = torch.sort(scores.detach().double().cpu()).values
    if len(s) < 2 or not math.isfinite(float(s[0])):
        return 1.0 if len(s) == 1 else 0.0
    s1, s2 = float(s[0]), float(s[1])
    if not math.isfinite(s2):
        return 1.0
    return 0.0 if s2 <= 0 else (s2 - s1) / s2


def _ground_truth(metadata: dict) -> dict[int, dict]:
    """``object_id -> {name, category}`` from the recording's ``scene_objects`` metadata (simulated scans)."""
    try:
        objs = json.loads(metadata.get("bishtorch", {}).get("scene_objects", "[]"))
        return {int(o["object_id"]): {"name": str(o["name"]), "category": str(o["category"])} for o in objs}
    except (ValueError, KeyError, TypeError):
        return {}


def cluster_records(run_: SceneRun, segmenter: BishSegmenter, truth: dict[int, dict] | None = None) -> list[dict]:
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


def part_clouds(run_: SceneRun, segmenter: BishSegmenter) -> list[SurfelCloud]:
    """The segmented clusters as clouds (labels = predicted parts), the ``parts`` derived data."""
    return [SurfelCloud(r.cloud.name, r.category, r.cloud.points.cpu(), r.cloud.normals.cpu(), r.cloud.radii.cpu(),
                        r.labels.cpu(), tuple(segmenter.bank.label_names[r.category])) for r in run_.clusters]


def scene_colors(run_: SceneRun) -> np.ndarray:
    """``[N, 3]`` uint8 colour of every map point: predicted part of its cluster, grey outside clusters."""
    from bishtorch import viz

    col = np.tile(GREY, (len(run_.surfels), 1))
    for r, cl in zip(run_.clusters, run_.segmentation.clusters, strict=True):
        lab = r.labels.cpu().numpy()
        c = viz.PALETTE[np.maximum(lab, 0) % len(viz.PALETTE)].copy()
        c[lab < 0] = DARK
        col[cl.index.cpu().numpy()] = c
    return col


def scene_picture(path: Path, run_: SceneRun, segmenter: BishSegmenter, cam: CameraCfg, poses: torch.Tensor,
                  title: str) -> Path:
    """``scene.png``: the map seen from the middle scan pose and from above, clusters coloured by predicted part
    and named with their predicted categories."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from bishtorch import viz
    from bishtorch.provenance import write_bytes

    P = run_.surfels.points.double().numpy()
    col = scene_colors(run_).astype(np.float64) / 255.0
    in_cluster = np.zeros(len(P), bool)
    for cl in run_.segmentation.clusters:
        in_cluster[cl.index.cpu().numpy()] = True
    rng = np.random.default_rng(0)
    bg = np.nonzero(~in_cluster)[0]
    if len(bg) > 20000:
        bg = np.sort(rng.choice(bg, 20000, replace=False))
    show = np.concatenate([bg, np.nonzero(in_cluster)[0]])
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5.6), gridspec_kw={"width_ratios": [1.35, 1]})
    # From the scan pose that sees every cluster closest to its optical axis (pinhole projection, far points
    # drawn first).
    Ts = poses.double().cpu().numpy()
    ends = np.concatenate([np.stack([cl.cloud.points.double().numpy().min(0), cl.cloud.points.double().numpy().max(0)])
                           for cl in run_.segmentation.clusters])                        # [2 K, 3] box corners
    rel = np.einsum("pij,pki->pkj", Ts[:, :3, :3], ends[None] - Ts[:, None, :3, 3])     # camera frame, [P, 2K, 3]
    z = np.maximum(rel[..., 2], 1e-6)
    off = np.maximum(np.abs(rel[..., 0]) / z * cam.fx / (cam.width / 2),     # 1 = at the image border
                     np.abs(rel[..., 1]) / z * cam.fy / (cam.height / 2))
    best = int(np.argmin(np.where((rel[..., 2] > 0).all(1), off.max(1), np.inf)))
    T = Ts[best]
    pc = (P[show] - T[:3, 3]) @ T[:3, :3]
    ok = pc[:, 2] > 1e-3
    idx, pc = show[ok], pc[ok]
    u, v = cam.fx * pc[:, 0] / pc[:, 2] + cam.cx, cam.fy * pc[:, 1] / pc[:, 2] + cam.cy
    order = np.argsort(-pc[:, 2])
    big = in_cluster[idx[order]]
    ax0.scatter(u[order], v[order], c=col[idx[order]], s=np.where(big, 3.0, 1.0), marker=".", linewidths=0)
    ax0.set_xlim(0, cam.width)
    ax0.set_ylim(cam.height, 0)
    ax0.set_aspect("equal")
    ax0.set_xticks([])
    ax0.set_yticks([])
    ax0.set_title(f"from scan pose {best}")
    # From above.
    ax1.scatter(P[show, 0], P[show, 1], c=col[show], s=np.where(in_cluster[show], 2.0, 0.5), marker=".",
                linewidths=0)
    ax1.set_aspect("equal")
    ax1.set_xlabel("x [m]")
    ax1.set_ylabel("y [m]")
    ax1.set_title("from above (robot frame)")
    handles = []
    for r, cl in zip(run_.clusters, run_.segmentation.clusters, strict=True):
        c = cl.cloud.points.double().numpy()
        text = f"{r.cloud.name}: {r.category}"
        ctr = c.mean(0)
        ax1.annotate(text, (ctr[0], ctr[1]), xytext=(0, 12), textcoords="offset points", ha="center", fontsize=9,
                     bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8})
        top = c[np.argmax(c[:, 2])]
        tc = (top - T[:3, 3]) @ T[:3, :3]
        if tc[2] > 1e-3:
            ax0.annotate(text, (cam.fx * tc[0] / tc[2] + cam.cx, cam.fy * tc[1] / tc[2] + cam.cy), xytext=(0, 10),
                         textcoords="offset points", ha="center", fontsize=9,
                         bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8})
        names = segmenter.bank.label_names[r.category]
        for k in sorted(k for k in set(r.labels.cpu().tolist()) if k >= 0):
            handles.append(Patch(color=viz.PALETTE[k % len(viz.PALETTE)] / 255.0,
                                 label=f"{r.cloud.name} {r.category}: {names[k] if k < len(names) else k}"))
    if handles:
        ax1.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return write_bytes(path, buf.getvalue())


def write_scene_files(out: Path, names: dict[str, str], run_: SceneRun, segmenter: BishSegmenter, cam: CameraCfg,
                      poses: torch.Tensor, recording: Path, title: str, mcap_metadata: dict | None = None
                      ) -> dict[str, Path]:
    """Write the picture, the coloured PLY and the recording with derived data into ``out``, all or none: staged
    in a temporary folder of ``out``, then renamed into place. ``names``: file name per kind (``png``, ``ply``,
    ``mcap``). Returns the paths by kind."""
    from bishtorch.io.clouds import write_point_cloud

    def write(stage: Path) -> dict[str, Path]:
        m = run_.surfels
        return {
            "png": scene_picture(stage / names["png"], run_, segmenter, cam, poses, title),
            "ply": write_point_cloud(stage / names["ply"], m.points.double().numpy(), scene_colors(run_),
                                     m.normals.double().numpy()),
            "mcap": append_derived(recording, stage / names["mcap"],
                                   {"fused": m, "clusters": run_.segmentation, "parts": part_clouds(run_, segmenter)},
                                   metadata=mcap_metadata),
        }

    return publish_staged(out, write)


def publish_staged(out: Path, write) -> dict[str, Path]:
    """All or none: ``write(stage)`` writes files into a temporary folder of ``out`` and returns their paths by
    kind; they are then renamed into ``out`` (the folder is removed either way). Returns the final paths."""
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".staging-", dir=out))
    try:
        staged = write(stage)
        final = {}
        for k, p in staged.items():
            final[k] = out / p.name
            os.replace(p, final[k])
        return final
    finally:
        shutil.rmtree(stage, ignore_errors=True)


# ----------------------------------------------------------------------------------------------------------------
# The command
# ----------------------------------------------------------------------------------------------------------------

def read_scan(cfg: SegmentSceneCfg, sec: dict[str, float]):
    """Read and validate ``cfg.recording`` -> ``(recording, Scan, camera)``; its time goes to ``sec["read"]``."""
    t = time.perf_counter()
    rec = read_recording(Path(cfg.recording), pose_tolerance_ns=cfg.pose_tolerance_ns)
    scan, cam = recording_to_scan(rec, joint_tolerance_ns=cfg.pose_tolerance_ns)
    sec["read"] = time.perf_counter() - t
    return rec, scan, cam


def bank_segmenter(cfg: SegmentSceneCfg, device, sec: dict[str, float]) -> tuple[BishSegmenter, dict]:
    """The segmenter of ``cfg``'s bank (loaded or built, :func:`segmenter_for`; time in ``sec["bank"]``).

    Raises:
        ConfigError: ``cfg.category`` is set and not a category of the bank.
    """
    seg_cfg = SegmenterCfg(cfg.views, cfg.render, cfg.bank, cfg.bish)
    t = time.perf_counter()
    segmenter, bank_info = segmenter_for(cfg.data, seg_cfg, device, cfg.bank_cache, cfg.progress)
    sec["bank"] = time.perf_counter() - t
    if cfg.category is not None and cfg.category not in segmenter.bank.categories:
        raise ConfigError(f"category={cfg.category!r} is not a category of the bank; it has: "
                          f"{', '.join(segmenter.bank.categories)}")
    return segmenter, bank_info


def run(cfg: SegmentSceneCfg) -> dict:
    """Run ``segment-scene`` with typed settings; returns what is written to ``result.json``.

    Raises:
        RecordingError, SceneError, ConfigError: bad recording, no cluster, unknown category / no cluster of it.
    """
    from bishtorch.device import resolve_device
    from bishtorch.provenance import versions, write_json

    t_all = time.perf_counter()
    sec: dict[str, float] = {}
    if not cfg.recording:
        raise ConfigError("no recording given: bishtorch segment-scene REC.mcap [key=value ...]")
    path = Path(cfg.recording)
    out = Path(cfg.out) if cfg.out else Path("outputs") / "segment-scene" / path.stem
    device = resolve_device(cfg.device)
    rec, scan, cam = read_scan(cfg, sec)
    fused = fuse_and_cluster(scan, cam, cfg.pipeline)          # the recording's errors before the bank's work
    segmenter, bank_info = bank_segmenter(cfg, device, sec)
    res = segment_scan(scan, cam, segmenter, cfg.pipeline, fused)
    sec.update(res.seconds)
    clusters = cluster_records(res, segmenter, _ground_truth(rec.metadata) if rec.has_ground_truth else None)
    selected = None
    if cfg.category is not None:
        selected = sorted((c for c in clusters if c["category"] == cfg.category), key=lambda c: -c["confidence"])
        if not selected:
            got = ", ".join(f"{c['name']}: {c['category']}" for c in clusters)
            raise SceneError(f"no cluster of category {cfg.category!r} among the {len(clusters)} clusters of "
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
        "category": cfg.category, "selected": selected, "clusters": clusters, "bank": bank_info,
        "seconds": sec, "device": str(device),
        "settings": {"data": dataclasses.asdict(cfg.data), "views": dataclasses.asdict(cfg.views),
                     "render": dataclasses.asdict(cfg.render), "bank": dataclasses.asdict(cfg.bank),
                     "bish": dataclasses.asdict(cfg.bish), "pipeline": dataclasses.asdict(cfg.pipeline)},
        "versions": versions(),
        "files": [str(p) for p in files.values()] + [str(out / "result.json")],
    }
    write_json(out / "result.json", result)
    return result


def _usage() -> str:
    return ("usage: bishtorch segment-scene REC.mcap [category=NAME] [out=DIR] [key=value ...]\n"
            "  e.g. bishtorch segment-scene outputs/demo/scan.mcap category=cup out=/tmp/seg\n"
            "  settings: configs/scene.yaml (data=, views=, render.*, bank.*, bish=, pipeline.fusion.*, ...)")


def recording_args(argv: list[str], command: str, usage: str) -> tuple[str, list[str]] | None:
    """``(recording, overrides)`` of ``bishtorch COMMAND REC.mcap key=value ...``; prints the error and returns
    ``None`` unless exactly one recording is given."""
    positional = [a for a in argv if "=" not in a]
    if len(positional) != 1:
        print(f"bishtorch {command}: expected one recording, got {len(positional)} "
              f"({' '.join(positional) or 'none'}); usage: bishtorch {command} {usage} (--help)", file=sys.stderr)
        return None
    return positional[0], [a for a in argv if "=" in a]


def main(argv: list[str]) -> int:
    from hydra.errors import HydraException

    from bishtorch.cli.hydra_compose import compose

    if any(a in ("-h", "--help") for a in argv):
        print(_usage())
        return 0
    args = recording_args(argv, "segment-scene", "REC.mcap [key=value ...]")
    if args is None:
        return 2
    try:
        d = compose("scene", args[1])
        d["recording"] = args[0]
        cfg = build(SegmentSceneCfg, d)
        result = run(cfg)
    except (ConfigError, RecordingError, SceneError, BankMismatchError, FileNotFoundError, HydraException,
            RuntimeError) as e:
        msg = " ".join(str(e).split())
        print(f"bishtorch segment-scene: {msg}", file=sys.stderr)
        return 2
    sec = result["seconds"]
    bank = result["bank"]
    print(f"{result['recording']}: {result['frames']} frames of {result['camera']['width']}x"
          f"{result['camera']['height']}, {result['map_points']} fused points, {len(result['clusters'])} clusters; "
          f"bank of {bank['objects']} objects ({'loaded' if bank['loaded'] else 'built'}: {bank['path']})")
    show = result["clusters"]
    if result["selected"] is not None:
        by = {c["index"]: c for c in show}
        show = [by[i] for i in result["selected"]]
        print(f"  clusters of category {result['category']} (most confident first):")
    for c in show:
        print("  " + _cluster_line(c))
    print("  seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in sec.items()))
    for p in result["files"]:
        print(f"  wrote {p}")
    return 0


def _cluster_line(c: dict) -> str:
    line = (f"{c['name']} ({c['points']} points, {c['views_kept']} views): {c['category']}, "
            f"confidence {c['confidence']:.2f}")
    t = c.get("truth")
    if t:
        line += f" [truth: {t.get('category', '?')} {t.get('name', '')}".rstrip()
        if t.get("point_accuracy") is not None:
            line += f", {100 * t['point_accuracy']:.1f} % of points correct"
        line += "]"
    return line
