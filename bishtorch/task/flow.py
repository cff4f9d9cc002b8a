"""The one scene-to-grasp orchestration: scan -> fuse -> table plane + clusters -> filter -> BiSH-PA (-> grasp).

Every command and experiment that goes from frames to segmented objects runs these functions: ``bishtorch demo``,
``segment-scene`` and ``grasp`` (:func:`segment_scan` on the frames read from a recording), the grasping trials
(:func:`segment_map` on the fused prefix of a simulated scan) and :func:`run_scene` (a simulated scan, start to
end). The grasp and motion stages follow on the same result (:func:`bishtorch.task.grasping.grasp_scene`).

The stages, each a small function of a lower layer:

1. :func:`~bishtorch.scene.scan.simulate_scan` (simulation only): ray-cast, noisy depth frames along a scan path;
2. :func:`~bishtorch.perception.stages.fuse_scan`: TSDF fusion into a labelled
   :class:`~bishtorch.sensor.frames.SurfelMap`;
3. :func:`~bishtorch.perception.stages.extract_objects`: RANSAC table plane and Euclidean clusters;
4. :func:`segment_cluster` per cluster: the cluster as a test cloud of unknown category, the viewpoint-aware
   filter (:func:`~bishtorch.perception.viewpoint_filter.viewpoint_filter`) picks the virtual views some scan pose
   saw, and :class:`~bishtorch.pipeline.segmenter.BishSegmenter` categorizes and segments it on those views only.

Settings: :class:`SceneStagesCfg` (fusion, clusters, viewpoint filter; the stages from frames to parts), and for a
simulated scan :class:`ScenePipelineCfg`, the same stages plus the camera, the noise and the capture-time model.
Result: :class:`SceneResult`. Error policy (``errors``): ``"raise"`` (the commands) stops at the first failure
of the input (no frames, frames without poses, nothing above the table, a cluster BiSH-PA cannot take) with a
:class:`~bishtorch.sensor.frames.SceneError` naming the cause; ``"record"`` (the trials) never raises for bad
input: a failed fusion or extraction is kept in ``SceneResult.error``, a failing cluster is skipped and listed in
``SceneResult.skipped``, so that a task on the result can report its cause.
"""

import time
from dataclasses import dataclass, field
from typing import Literal

from torch import Tensor

from bishtorch.perception.clusters import ClusterCfg, Segmentation
from bishtorch.perception.fusion import FusionCfg
from bishtorch.perception.stages import cluster_cloud, extract_objects, fuse_scan
from bishtorch.perception.viewpoint_filter import ViewFilterCfg, ViewFilterResult, viewpoint_filter
from bishtorch.pipeline.segmenter import MIN_POINTS, BishSegmenter, Prediction
from bishtorch.scene.noise import NoiseCfg
from bishtorch.scene.scan import simulate_scan
from bishtorch.scene.scan_path import ScanPath
from bishtorch.scene.tabletop import Scene
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import Scan, SceneError, SurfelMap
from bishtorch.structures import SurfelCloud

__all__ = ["Errors", "SceneStagesCfg", "ScenePipelineCfg", "ClusterResult", "SceneResult", "segment_cluster",
           "segment_clusters", "fuse_and_cluster", "segment_map", "segment_scan", "run_scene"]

Errors = Literal["raise", "record"]
_CAUGHT = (SceneError, ValueError, RuntimeError)     # what "record" keeps instead of raising


@dataclass(frozen=True)
class SceneStagesCfg:
    """The stages from frames to segmented clusters (``pipeline`` of ``configs/scene.yaml``, ``scene.pipeline`` of
    ``configs/demo.yaml``; typed, Hydra stays in ``bishtorch.cli``).

    Attributes:
        fusion: TSDF fusion; labels from every other pixel row and column (``pixel_stride=2``: at 640 x 480 the
            label transfer is ~2.5 x faster, 99.9 % of the points get the same labels on the benchmark scene).
        clusters: table plane and Euclidean clustering.
        view_filter: viewpoint-aware filter; ``None`` = every virtual view is used.
    """

    fusion: FusionCfg = field(default_factory=lambda: FusionCfg(pixel_stride=2))
    clusters: ClusterCfg = field(default_factory=ClusterCfg)
    view_filter: ViewFilterCfg | None = field(default_factory=ViewFilterCfg)


@dataclass(frozen=True)
class ScenePipelineCfg(SceneStagesCfg):
    """:class:`SceneStagesCfg` plus what a simulated scan needs (:func:`run_scene`, the RD-like builder).

    Attributes:
        camera: the depth camera (defaults: Astra-S, ``configs/camera/astra_s.yaml``).
        noise: depth noise; ``None`` = noise-free frames.
        joint_speed: joint speed of the moves between scan poses [rad/s] (capture times only).
        dwell_s: wait at each pose before its frame is taken [s].
    """

    camera: CameraCfg = field(default_factory=CameraCfg)
    noise: NoiseCfg | None = field(default_factory=NoiseCfg)
    joint_speed: float = 0.5
    dwell_s: float = 0.5

    def __post_init__(self):
        if self.joint_speed <= 0 or self.dwell_s < 0:
            raise ValueError("need joint_speed > 0 and dwell_s >= 0")


@dataclass
class ClusterResult:
    """BiSH-PA output for one cluster.

    Attributes:
        index: position of the cluster in ``Segmentation.clusters``.
        cloud: the test cloud given to the segmenter (category ``""``, labels ``-1``: no ground truth).
        object_id, purity: the cluster's ground-truth match (evaluation only; ``-1`` when unknown).
        category: predicted category.
        labels: ``[n]`` predicted part label per cluster point (the predicted category's label ids).
        scores: ``[C]`` categorization scores (smaller is better).
        views: ``[V]`` bool virtual views used (the filter's mask, after its fallback; all True without filter).
        filter: the :class:`ViewFilterResult` (``None`` without filter).
        seconds: per-phase wall time ``{"filter", "render", "categorize", "segment"}`` [s].
        prediction: the segmenter's full :class:`~bishtorch.pipeline.segmenter.Prediction`.
    """

    index: int
    cloud: SurfelCloud
    object_id: int
    purity: float
    category: str
    labels: Tensor
    scores: Tensor
    views: Tensor
    filter: ViewFilterResult | None
    seconds: dict[str, float]
    prediction: Prediction

    @property
    def fallback(self) -> bool:
        """True when the filter accepted no view and fell back to all of them."""
        return bool(self.filter is not None and self.filter.fallback)


@dataclass
class SceneResult:
    """What the scene stages produced, each stage's wall time [s] in ``seconds`` (``scan``, ``fuse``, ``clusters``,
    ``bish``: the stages that ran).

    Attributes:
        scan: the scan (``None`` when the stages started from a fused map, :func:`segment_map`).
        surfels: the fused map, or ``None`` when the fusion failed (``errors="record"``).
        segmentation: table plane + clusters, or ``None`` when the extraction failed (``errors="record"``).
        clusters: one :class:`ClusterResult` per segmented cluster (``index`` = its position in
            ``segmentation.clusters``).
        seconds: per stage [s].
        skipped: ``(cluster index, reason)`` of the clusters left out (``errors="record"``).
        error: why the fusion or the extraction failed (``""`` when it did not).
    """

    scan: Scan | None
    surfels: SurfelMap | None
    segmentation: Segmentation | None
    clusters: list[ClusterResult]
    seconds: dict[str, float]
    skipped: list[tuple[int, str]] = field(default_factory=list)
    error: str = ""

    def phase_seconds(self) -> dict[str, float]:
        """Table IV's scene phases [s]: ``cluster_extraction``, ``filter`` and ``classification_segmentation``
        (the last two summed over the clusters)."""
        return {"cluster_extraction": float(self.seconds.get("clusters", 0.0)),
                "filter": sum(float(r.seconds.get("filter", 0.0)) for r in self.clusters),
                "classification_segmentation": sum(float(r.seconds.get(k, 0.0)) for r in self.clusters
                                                   for k in ("render", "categorize", "segment"))}


def _timed(fn, seconds: dict, key: str):
    t0 = time.perf_counter()
    out = fn()
    seconds[key] = time.perf_counter() - t0
    return out


def segment_cluster(cloud: SurfelCloud, scan_poses: Tensor, surfels, segmenter: BishSegmenter,
                    filter_cfg: ViewFilterCfg | None = ViewFilterCfg()) -> tuple:
    """Viewpoint filter + BiSH-PA on one test cloud.

    Args:
        cloud: ``[n]`` test cloud (world frame).
        scan_poses: ``[P, 4, 4]`` camera poses of the scan.
        surfels: the scene map (occluders of the filter's condition 4) or None.
        segmenter: the segmenter; the cloud is moved to its bank's device.
        filter_cfg: filter settings; ``None`` = all views.

    Returns:
        ``(prediction, views [V] bool, ViewFilterResult | None, seconds)``.
    """
    if len(cloud) < MIN_POINTS:
        raise SceneError(f"cluster {cloud.name}: {len(cloud)} points, BiSH-PA needs at least {MIN_POINTS}")
    dev = segmenter.bank.labels.device
    cloud = cloud.to(dev)
    seconds: dict[str, float] = {"filter": 0.0}
    vcfg, rcfg = segmenter.cfg.views, segmenter.cfg.render
    flt = None
    if filter_cfg is not None:
        flt = _timed(lambda: viewpoint_filter(cloud, scan_poses.to(dev), surfels, filter_cfg, vcfg, rcfg),
                     seconds, "filter")
        views = flt.mask
        if not bool(views.any()):
            raise SceneError(f"cluster {cloud.name}: the viewpoint filter kept no virtual view "
                             f"(on_empty={filter_cfg.on_empty!r})")
    else:
        views = None
    test = _timed(lambda: segmenter.render_test([cloud], views), seconds, "render")
    entry, scores = _timed(lambda: segmenter.categorize_turns(test), seconds, "categorize")
    e, scores = int(entry[0]), scores[0]
    c = int(scores.argmin())
    pred = _timed(lambda: segmenter.segment_views(cloud, test, e, c), seconds, "segment")
    used = test.valid[e] if views is None else views.to(dev)
    return pred._replace(scores=scores), used, flt, seconds


def _segment_all(seg: Segmentation, surfels: SurfelMap | None, scan_poses: Tensor, segmenter: BishSegmenter,
                 filter_cfg: ViewFilterCfg | None, errors: Errors, min_points: int
                 ) -> tuple[list[ClusterResult], list[tuple[int, str]]]:
    """:func:`segment_cluster` on every cluster: ``"raise"`` stops at the first failure, ``"record"`` skips the
    clusters with fewer than ``min_points`` points and those that fail (listed with the reason)."""
    out, skipped = [], []
    for i, cl in enumerate(seg.clusters):
        if errors == "record" and len(cl) < min_points:
            skipped.append((i, f"{len(cl)} points < {min_points}"))
            continue
        try:
            cloud = cluster_cloud(cl, f"cluster{i}")
            pred, views, flt, sec = segment_cluster(cloud, scan_poses, surfels, segmenter, filter_cfg)
        except _CAUGHT as e:
            if errors == "raise":
                raise
            skipped.append((i, str(e)))
            continue
        out.append(ClusterResult(i, cloud, cl.object_id, cl.purity, pred.category, pred.labels, pred.scores,
                                 views, flt, sec, pred))
    return out, skipped


def segment_clusters(segmentation: Segmentation, surfels: SurfelMap | None, scan_poses: Tensor,
                     segmenter: BishSegmenter, filter_cfg: ViewFilterCfg | None = ViewFilterCfg()
                     ) -> list[ClusterResult]:
    """Categorize and segment every cluster of a segmentation (error policy ``"raise"``).

    Args:
        segmentation: from :func:`~bishtorch.perception.stages.extract_objects`.
        surfels: the fused map (the filter's occluders; ``None`` = no occlusion test).
        scan_poses: ``[P, 4, 4]`` camera poses of the frames that were fused.
        segmenter: a built :class:`BishSegmenter`.
        filter_cfg: viewpoint-aware filter settings; ``None`` = every virtual view.

    Returns:
        One :class:`ClusterResult` per cluster, in the segmentation's order (largest first).

    Raises:
        SceneError: no cluster, or a cluster too small for BiSH-PA.
    """
    if not segmentation.clusters:
        raise SceneError("no cluster to segment")
    return _segment_all(segmentation, surfels, scan_poses, segmenter, filter_cfg, "raise", MIN_POINTS)[0]


def _extract(res: SceneResult, stages: SceneStagesCfg, scene: Scene | None, errors: Errors) -> SceneResult:
    """Table plane + clusters of ``res.surfels`` into ``res`` (``seconds["clusters"]``)."""
    t = time.perf_counter()
    try:
        res.segmentation = extract_objects(res.surfels, stages.clusters, scene)
    except _CAUGHT as e:
        if errors == "raise":
            raise
        res.error = str(e)
    res.seconds["clusters"] = time.perf_counter() - t
    return res


def fuse_and_cluster(scan: Scan, cam: CameraCfg, stages: SceneStagesCfg = SceneStagesCfg(), scene: Scene | None = None,
                     errors: Errors = "raise") -> SceneResult:
    """TSDF fusion, table plane and clusters of one scan, timed (``fuse``, ``clusters``); no BiSH-PA yet
    (``clusters`` of the result is empty). ``scene`` adds ground-truth categories (evaluation only).

    Raises:
        SceneError: (``errors="raise"``) empty frames, frames without poses, no table, no cluster.
    """
    res = SceneResult(scan, None, None, [], {})
    t = time.perf_counter()
    try:
        res.surfels = fuse_scan(scan, cam, stages.fusion)
    except SceneError as e:
        if errors == "raise":
            raise
        res.error = str(e)
    res.seconds["fuse"] = time.perf_counter() - t
    return res if res.surfels is None else _extract(res, stages, scene, errors)


def _segment(res: SceneResult, scan_poses: Tensor, segmenter: BishSegmenter, stages: SceneStagesCfg,
             errors: Errors, min_points: int) -> SceneResult:
    """BiSH-PA on the clusters of ``res`` (``seconds["bish"]``); nothing to do after a recorded failure."""
    if res.segmentation is None:
        return res
    t = time.perf_counter()
    try:
        if errors == "raise" and not res.segmentation.clusters:
            raise SceneError("no cluster to segment")
        res.clusters, res.skipped = _segment_all(res.segmentation, res.surfels, scan_poses, segmenter,
                                                 stages.view_filter, errors, min_points)
    except SceneError:
        raise
    except ValueError as e:                     # e.g. a cloud the renderer refuses
        raise SceneError(str(e)) from e
    res.seconds["bish"] = time.perf_counter() - t
    return res


def segment_map(surfels: SurfelMap, scan_poses: Tensor, segmenter: BishSegmenter,
                stages: SceneStagesCfg = SceneStagesCfg(), scene: Scene | None = None, errors: Errors = "record",
                min_points: int = MIN_POINTS) -> SceneResult:
    """Clusters, viewpoint filter and BiSH-PA on an already fused map (the trials fuse each scan prefix once for
    the runs with and without the filter).

    Args:
        surfels: the fused map ``[N]``.
        scan_poses: ``[F, 4, 4]`` camera poses of the fused frames (the filter's robot viewpoints).
        segmenter: a built BiSH-PA segmenter.
        stages: clusters and viewpoint filter (``fusion`` is not used here).
        scene: optional :class:`~bishtorch.scene.tabletop.Scene` (ground-truth categories, evaluation only).
        errors: the error policy (module docstring); with ``"record"`` clusters under ``min_points`` are skipped.
    """
    res = _extract(SceneResult(None, surfels, None, [], {}), stages, scene, errors)
    return _segment(res, scan_poses, segmenter, stages, errors, min_points)


def segment_scan(scan: Scan, cam: CameraCfg, segmenter: BishSegmenter, stages: SceneStagesCfg = SceneStagesCfg(),
                 fused: SceneResult | None = None, scene: Scene | None = None, errors: Errors = "raise",
                 min_points: int = MIN_POINTS) -> SceneResult:
    """Fuse, cluster (or take ``fused``, from :func:`fuse_and_cluster`), then filter the views of and segment
    every cluster, timed per stage (``fuse``, ``clusters``, ``bish``).

    Raises:
        SceneError: (``errors="raise"``) empty frames, no table, no cluster, a cluster BiSH-PA cannot take.
    """
    res = fuse_and_cluster(scan, cam, stages, scene, errors) if fused is None else fused
    res = SceneResult(res.scan, res.surfels, res.segmentation, [], dict(res.seconds), [], res.error)
    return _segment(res, scan.poses, segmenter, stages, errors, min_points)


def run_scene(scene: Scene, path: ScanPath, segmenter: BishSegmenter, cfg: ScenePipelineCfg = ScenePipelineCfg(),
              seed: int = 0, errors: Errors = "raise") -> SceneResult:
    """Scan, fuse, cluster and segment one simulated scene (all stages, timed; ``scene`` gives the clusters their
    ground-truth categories, evaluation only)."""
    sec: dict[str, float] = {}
    scan = _timed(lambda: simulate_scan(scene, path, cfg.camera, cfg.noise, seed, cfg.joint_speed, cfg.dwell_s),
                  sec, "scan")
    res = segment_scan(scan, cfg.camera, segmenter, cfg, scene=scene, errors=errors)
    res.seconds = {**sec, **res.seconds}
    return res
