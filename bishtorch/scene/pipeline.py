"""End-to-end tabletop pipeline on simulated scans: scan -> fuse -> table plane + clusters -> filter -> BiSH-PA.

The stages, each a small function over the existing modules:

1. :func:`simulate_scan`: ray-cast depth / object-id / part-label frames at every pose of a
   :class:`~bishtorch.scene.scan_path.ScanPath` (:func:`~bishtorch.scene.depth.render_depth`), then the depth
   noise (:func:`~bishtorch.scene.noise.apply_noise`, one call on the whole batch: much faster than frame by
   frame on a busy CPU), with simulated capture times. Returns a :class:`Scan`. The noise of a frame depends on
   the whole path; a partial scan that must share its frames with the full one is :meth:`Scan.prefix` of it
   (the noise-free frames of :func:`~bishtorch.scene.scan_path.partial_path` are a prefix anyway).
2. :func:`fuse_scan`: TSDF fusion into a labelled :class:`~bishtorch.scene.fusion.SurfelMap`.
3. :func:`extract_objects`: RANSAC table plane and Euclidean clusters
   (:func:`~bishtorch.scene.clusters.segment_tabletop`).
4. :func:`segment_clusters`: each cluster becomes a :class:`~bishtorch.structures.SurfelCloud` of unknown
   category (no ground truth), the viewpoint-aware filter (:func:`~bishtorch.scene.viewpoint_filter.viewpoint_filter`)
   picks the virtual views some scan pose saw, and :class:`~bishtorch.pipeline.segmenter.BishSegmenter`
   categorizes and segments it on those views only.

Capture times model a stop-and-go scan: the arm moves joint-interpolated between poses at ``joint_speed``
(the slowest joint sets the duration) and waits ``dwell_s`` at each pose before the frame is taken
(``t_0 = dwell_s``).

Every failure of the input (no frames, frames without poses, nothing above the table, a cluster too small
for BiSH-PA) raises :class:`SceneError` with the cause.
"""

import time
from dataclasses import dataclass, field

import torch
from torch import Tensor

from bishtorch.pipeline.segmenter import MIN_POINTS, BishSegmenter, Prediction
from bishtorch.scene.camera import CameraCfg
from bishtorch.scene.clusters import Cluster, ClusterCfg, Segmentation, segment_tabletop
from bishtorch.scene.depth import Frame, render_depth
from bishtorch.scene.fusion import FusionCfg, SurfelMap, fuse_frames
from bishtorch.scene.noise import NoiseCfg, apply_noise
from bishtorch.scene.scan_path import ScanPath
from bishtorch.scene.tabletop import Scene
from bishtorch.scene.viewpoint_filter import ViewFilterCfg, ViewFilterResult, viewpoint_filter
from bishtorch.structures import SurfelCloud

__all__ = ["SceneError", "ScenePipelineCfg", "Scan", "ClusterResult", "SceneResult", "simulate_scan",
           "capture_times", "fuse_scan", "extract_objects", "cluster_cloud", "segment_cluster",
           "segment_clusters", "run_scene"]


class SceneError(ValueError):
    """The scene pipeline cannot go on with this input (the message says why)."""


@dataclass(frozen=True)
class ScenePipelineCfg:
    """Settings of the whole scene pipeline (typed; Hydra stays in ``bishtorch.cli``).

    Attributes:
        camera: the depth camera (defaults: Astra-S, ``configs/camera/astra_s.yaml``).
        noise: depth noise; ``None`` = noise-free frames.
        fusion: TSDF fusion; labels from every other pixel row and column (``pixel_stride=2``: at 640 x 480 the
            label transfer is ~2.5 x faster, 99.9 % of the points get the same labels on the benchmark scene).
        clusters: table plane and Euclidean clustering.
        view_filter: viewpoint-aware filter; ``None`` = every virtual view is used.
        joint_speed: joint speed of the moves between scan poses [rad/s] (capture times only).
        dwell_s: wait at each pose before its frame is taken [s].
    """

    camera: CameraCfg = field(default_factory=CameraCfg)
    noise: NoiseCfg | None = field(default_factory=NoiseCfg)
    fusion: FusionCfg = field(default_factory=lambda: FusionCfg(pixel_stride=2))
    clusters: ClusterCfg = field(default_factory=ClusterCfg)
    view_filter: ViewFilterCfg | None = field(default_factory=ViewFilterCfg)
    joint_speed: float = 0.5
    dwell_s: float = 0.5

    def __post_init__(self):
        if self.joint_speed <= 0 or self.dwell_s < 0:
            raise ValueError("need joint_speed > 0 and dwell_s >= 0")


@dataclass
class Scan:
    """A simulated scan (CPU tensors; ``F`` frames of ``H x W`` pixels).

    Attributes:
        frames: batched :class:`~bishtorch.scene.depth.Frame` ``[F, H, W]``: depth [m], per-pixel object id and
            part label, normals, and ``pose [F, 4, 4]`` (``world <- camera_optical``).
        q: ``[F, 6]`` joint states [rad] at the captures.
        times: ``[F]`` float64 capture times [s] from the start of the scan.
        seed: the noise seed (of the whole batch of frames).
        noisy: whether the noise model was applied.
    """

    frames: Frame
    q: Tensor
    times: Tensor
    seed: int = 0
    noisy: bool = True

    @property
    def poses(self) -> Tensor:
        """``[F, 4, 4]`` camera poses (``world <- camera_optical``)."""
        return self.frames.pose

    def __len__(self) -> int:
        return int(self.frames.depth.shape[0])

    def prefix(self, n: int) -> "Scan":
        """The first ``n`` frames (a partial scan along the same path), ``1 <= n <= len(self)``."""
        if not 1 <= n <= len(self):
            raise SceneError(f"prefix of {n} frames asked from a scan of {len(self)}")
        return Scan(self.frames[:n], self.q[:n], self.times[:n], self.seed, self.noisy)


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
    """Output of :func:`run_scene`: every stage's result and its wall time [s]."""

    scan: Scan
    surfels: SurfelMap
    segmentation: Segmentation
    clusters: list[ClusterResult]
    seconds: dict[str, float]


# --- scanning ------------------------------------------------------------------------------------------------
def capture_times(q: Tensor, joint_speed: float = 0.5, dwell_s: float = 0.5) -> Tensor:
    """Stop-and-go capture times ``[F]`` float64 [s] of joint states ``q [F, 6]`` (module docstring)."""
    if q.dim() != 2 or q.shape[0] == 0:
        raise SceneError(f"joint states must be [F, 6] with F >= 1, got {tuple(q.shape)}")
    qd = q.detach().double().cpu()
    move = (qd[1:] - qd[:-1]).abs().amax(-1) / joint_speed                      # [F - 1]
    steps = torch.cat([qd.new_zeros(1), move]) + dwell_s
    return steps.cumsum(0)


def _check_path(path: ScanPath) -> Tensor:
    """The path's poses ``[P, 4, 4]`` float64, validated."""
    T = torch.as_tensor(path.camera_poses)
    if T.dim() != 3 or tuple(T.shape[-2:]) != (4, 4) or T.shape[0] == 0:
        raise SceneError(f"scan path has no usable poses: camera_poses {tuple(T.shape)} (need [P, 4, 4], P >= 1)")
    if path.q.shape[0] != T.shape[0]:
        raise SceneError(f"scan path: {path.q.shape[0]} joint states for {T.shape[0]} poses")
    if not bool(torch.isfinite(T).all()):
        raise SceneError("scan path: non-finite camera poses")
    return T.double().cpu()


def simulate_scan(scene: Scene, path: ScanPath, cam: CameraCfg, noise: NoiseCfg | None = NoiseCfg(),
                  seed: int = 0, joint_speed: float = 0.5, dwell_s: float = 0.5) -> Scan:
    """Capture one frame at every pose of ``path``.

    Args:
        scene: the tabletop scene (robot frame).
        path: the scan path (``P`` poses); ``path.q [P, 6]`` become the joint states.
        cam: the depth camera.
        noise: noise settings (``None`` or ``enabled=False``: noise-free).
        seed: noise seed.
        joint_speed, dwell_s: capture-time model (module docstring).

    Returns:
        The :class:`Scan` (``F = P`` frames, CPU).

    Raises:
        SceneError: a path without poses.
    """
    T = _check_path(path)
    frames = render_depth(scene, cam, T)
    noisy = noise is not None and noise.enabled
    if noisy:
        frames = apply_noise(frames, cam, noise, int(seed))
    q = torch.as_tensor(path.q).detach().cpu()
    return Scan(frames, q, capture_times(q, joint_speed, dwell_s), int(seed), noisy)


# --- fusion and clusters ---------------------------------------------------------------------------------------
def _check_frames(frames: Frame, cam: CameraCfg) -> None:
    """Raise :class:`SceneError` for frames that cannot be fused (no frames, no poses, no depth)."""
    if frames is None or frames.depth is None or frames.depth.numel() == 0:
        raise SceneError("empty scan: no frames")
    depth = frames.depth if frames.depth.dim() == 3 else frames.depth[None]
    F = depth.shape[0]
    pose = frames.pose
    if pose is None or pose.numel() == 0:
        raise SceneError(f"{F} frames without camera poses")
    if tuple(pose.reshape(-1, *pose.shape[-2:]).shape) != (F, 4, 4):
        raise SceneError(f"frames without a [4, 4] pose each: pose {tuple(pose.shape)} for {F} frames")
    if not bool(torch.isfinite(pose).all()):
        raise SceneError("non-finite camera poses")
    if tuple(depth.shape[-2:]) != (cam.height, cam.width):
        raise SceneError(f"frames are {tuple(depth.shape[-2:])} px, camera is {(cam.height, cam.width)}")
    if not bool((depth > 0).any()):
        raise SceneError(f"empty frames: none of the {F} frames has a depth return")


def fuse_scan(scan: Scan, cam: CameraCfg, cfg: FusionCfg = FusionCfg()) -> SurfelMap:
    """TSDF-fuse a scan into a labelled surfel map (``[N]`` rows, world frame, CPU).

    Raises:
        SceneError: empty frames, frames without poses, or nothing fused (the fusion's reason).
    """
    _check_frames(scan.frames, cam)
    try:
        return fuse_frames(scan.frames, cam, cfg)
    except ValueError as e:
        raise SceneError(f"fusion failed: {e}") from e


def extract_objects(surfels: SurfelMap, cfg: ClusterCfg = ClusterCfg(), scene: Scene | None = None) -> Segmentation:
    """Table plane + Euclidean clusters of a fused map (``scene`` adds ground-truth categories for evaluation).

    Raises:
        SceneError: an empty map, no table plane, or no cluster above the table.
    """
    if len(surfels) == 0:
        raise SceneError("empty surfel map")
    try:
        seg = segment_tabletop(surfels, cfg, scene)
    except ValueError as e:
        raise SceneError(f"table segmentation failed: {e}") from e
    if not seg.clusters:
        n_above = int(seg.above.sum())
        raise SceneError(f"no cluster found: {n_above} of {len(surfels)} points lie more than th_plane="
                         f"{cfg.th_plane} m above the table, none in a cluster of >= {cfg.min_cluster_size} points")
    return seg


# --- BiSH-PA on the clusters ------------------------------------------------------------------------------------
def cluster_cloud(cluster: Cluster, name: str | None = None) -> SurfelCloud:
    """A cluster as a test :class:`SurfelCloud` of unknown category: points, normals, radii; labels ``-1``."""
    c = cluster.cloud
    if len(c) == 0:
        raise SceneError(f"cluster {name or c.name} is empty")
    return SurfelCloud(name or c.name, "", c.points, c.normals, c.radii,
                       torch.full((len(c),), -1, dtype=torch.long, device=c.points.device))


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
    scores = _timed(lambda: segmenter.categorize_views(test), seconds, "categorize")[0]
    c = int(scores.argmin())
    pred = _timed(lambda: segmenter.segment_views(cloud, test, 0, c), seconds, "segment")
    used = test.valid[0] if views is None else views.to(dev)
    return pred._replace(scores=scores), used, flt, seconds


def segment_clusters(segmentation: Segmentation, surfels: SurfelMap | None, scan_poses: Tensor,
                     segmenter: BishSegmenter, filter_cfg: ViewFilterCfg | None = ViewFilterCfg()
                     ) -> list[ClusterResult]:
    """Categorize and segment every cluster of a segmentation.

    Args:
        segmentation: from :func:`extract_objects`.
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
    out = []
    for i, cl in enumerate(segmentation.clusters):
        cloud = cluster_cloud(cl, f"cluster{i}")
        pred, views, flt, sec = segment_cluster(cloud, scan_poses, surfels, segmenter, filter_cfg)
        out.append(ClusterResult(i, cloud, cl.object_id, cl.purity, pred.category, pred.labels, pred.scores,
                                 views, flt, sec, pred))
    return out


def run_scene(scene: Scene, path: ScanPath, segmenter: BishSegmenter, cfg: ScenePipelineCfg = ScenePipelineCfg(),
              seed: int = 0) -> SceneResult:
    """Scan, fuse, cluster and segment one scene (all stages, timed)."""
    sec: dict[str, float] = {}
    scan = _timed(lambda: simulate_scan(scene, path, cfg.camera, cfg.noise, seed, cfg.joint_speed, cfg.dwell_s),
                  sec, "scan")
    surfels = _timed(lambda: fuse_scan(scan, cfg.camera, cfg.fusion), sec, "fuse")
    seg = _timed(lambda: extract_objects(surfels, cfg.clusters, scene), sec, "clusters")
    res = _timed(lambda: segment_clusters(seg, surfels, scan.poses, segmenter, cfg.view_filter), sec, "bish")
    return SceneResult(scan, surfels, seg, res, sec)
