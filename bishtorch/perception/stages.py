"""The perception stages of a scan: TSDF fusion of its frames, table plane + object clusters, a cluster as a test
cloud. Every failure of the input raises :class:`~bishtorch.sensor.frames.SceneError` with the cause."""

import torch

from bishtorch.perception.clusters import Cluster, ClusterCfg, Segmentation, segment_tabletop
from bishtorch.perception.fusion import FusionCfg, fuse_frames
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import Frame, Scan, SceneError, SurfelMap
from bishtorch.structures import SurfelCloud

__all__ = ["fuse_scan", "extract_objects", "cluster_cloud"]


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


def extract_objects(surfels: SurfelMap, cfg: ClusterCfg = ClusterCfg(), scene=None) -> Segmentation:
    """Table plane + Euclidean clusters of a fused map (``scene``, a simulated
    :class:`~bishtorch.scene.tabletop.Scene`, adds ground-truth categories for evaluation).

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


def cluster_cloud(cluster: Cluster, name: str | None = None) -> SurfelCloud:
    """A cluster as a test :class:`SurfelCloud` of unknown category: points, normals, radii; labels ``-1``."""
    c = cluster.cloud
    if len(c) == 0:
        raise SceneError(f"cluster {name or c.name} is empty")
    return SurfelCloud(name or c.name, "", c.points, c.normals, c.radii,
                       torch.full((len(c),), -1, dtype=torch.long, device=c.points.device))
