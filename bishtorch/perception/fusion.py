"""Fuse depth frames with known poses into a labelled surfel map (Open3D tensor TSDF + label transfer).

Pipeline (:func:`fuse_frames`):

1. TSDF integration of every frame into an Open3D ``VoxelBlockGrid`` (CPU, hash-mapped blocks that grow as
   needed). Open3D's integration kernel looks a voxel up in pixel ``floor(u)`` for the continuous projection
   ``u = fx x / z + cx``, i.e. pixel centres at ``u + 0.5`` -- the convention of
   :mod:`bishtorch.sensor.camera`, so the intrinsics are passed unchanged (checked by the tests: a tilted plane
   is recovered without bias).
2. Surface extraction: the TSDF zero crossings (at most 3 per voxel, one per axis) with TSDF-gradient normals
   (pointing to free space, i.e. towards the cameras), kept where the voxel was seen in at least
   ``min_weight`` frames and, optionally, inside ``bounds``; sorted by ``(x, y, z)`` for a reproducible order.
3. Surfel radii: distance to the ``radius_k``-th nearest extracted point (about the point spacing, so
   neighbouring disks overlap and a fused surface is closed for occlusion tests), clamped.
4. Labels: each point takes the (object id, part label) pair most frequent among its ``label_k`` nearest
   back-projected labelled pixels of all frames (scipy ``cKDTree``; ties: the nearest), ``-1`` when the
   nearest pixel is farther than ``label_max_dist``.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from bishtorch.sensor.camera import CameraCfg, backproject, transform_points
from bishtorch.sensor.frames import NO_RETURN, Frame, SurfelMap, stack_frames

__all__ = ["FusionCfg", "fuse_frames", "labelled_pixels", "vote_labels", "surfel_radii"]


@dataclass(frozen=True)
class FusionCfg:
    """TSDF fusion settings (metres).

    Attributes:
        voxel_size: TSDF voxel edge (5 mm: finer than ``R_octree`` and about an Astra-S pixel footprint
            at 1.5-2 m).
        trunc_voxels: truncation distance in voxels (``sdf_trunc = trunc_voxels * voxel_size``).
        depth_min, depth_max: depth interval integrated; ``None`` = the camera's ``min_range`` / ``max_range``.
        block_resolution: voxels per block edge of the hash map.
        block_count: initial number of blocks (the hash map grows when needed).
        min_weight: keep surface points of voxels observed in at least this many frames.
        bounds: optional ``((x0, y0, z0), (x1, y1, z1))`` crop box of the map (world frame).
        radius_k: surfel radius = distance to this nearest neighbour (self excluded).
        min_radius, max_radius: radius clamp; ``None`` = ``0.5`` / ``4`` voxels.
        label_k: labelled pixels voting per point (1 = nearest pixel).
        label_max_dist: a point farther than this from every labelled pixel gets ``-1``; ``None`` = 2 voxels.
        pixel_stride: use every ``pixel_stride``-th row and column of the label images (memory of the tree).
    """

    voxel_size: float = 0.005
    trunc_voxels: float = 4.0
    depth_min: float | None = None
    depth_max: float | None = None
    block_resolution: int = 8
    block_count: int = 20000
    min_weight: int = 1
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    radius_k: int = 4
    min_radius: float | None = None
    max_radius: float | None = None
    label_k: int = 1
    label_max_dist: float | None = None
    pixel_stride: int = 1

    def __post_init__(self):
        if self.voxel_size <= 0 or self.trunc_voxels <= 0:
            raise ValueError("voxel_size and trunc_voxels must be positive")
        if self.min_weight < 1 or self.radius_k < 1 or self.label_k < 1 or self.pixel_stride < 1:
            raise ValueError("min_weight, radius_k, label_k, pixel_stride must be >= 1")


def labelled_pixels(frames: Frame, cam: CameraCfg, stride: int = 1,
                    depth_range: tuple[float, float] | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """Back-project the valid pixels of ``frames [F, H, W]`` into the world.

    Returns:
        ``(points [M, 3] float64, object_id [M], part_label [M])``.
    """
    d = frames.depth[:, ::stride, ::stride]
    valid = d > 0
    if depth_range is not None:
        valid &= (d >= depth_range[0]) & (d <= depth_range[1])
    pts_cam = backproject(frames.depth.double(), cam)[:, ::stride, ::stride]           # [F, h, w, 3]
    pts = transform_points(frames.pose.double(), pts_cam)                             # [F, h, w, 3]
    obj = frames.object_id[:, ::stride, ::stride]
    lab = frames.part_label[:, ::stride, ::stride]
    return pts[valid], obj[valid].long(), lab[valid].long()


def vote_labels(nbr_obj: Tensor, nbr_lab: Tensor, missing: Tensor) -> tuple[Tensor, Tensor]:
    """Most frequent (object id, part label) pair among each row's neighbours (ties: the lowest column).

    Args:
        nbr_obj, nbr_lab: ``[N, k]`` ids / labels of the neighbours, nearest first.
        missing: ``[N, k]`` bool, neighbours that do not vote.

    Returns:
        ``(object_id [N], part_label [N])``; ``-1`` where every neighbour is missing.
    """
    N, k = nbr_obj.shape
    same = (nbr_obj[:, :, None] == nbr_obj[:, None, :]) & (nbr_lab[:, :, None] == nbr_lab[:, None, :])
    same &= ~missing[:, None, :]
    counts = same.sum(-1)                                                  # [N, k]
    rank = torch.arange(k, device=nbr_obj.device)
    score = torch.where(missing, torch.full_like(counts, -1), counts * (k + 1) - rank)
    best = score.argmax(1, keepdim=True)
    none = missing.all(1)
    obj = torch.where(none, NO_RETURN, nbr_obj.gather(1, best)[:, 0])
    lab = torch.where(none, NO_RETURN, nbr_lab.gather(1, best)[:, 0])
    return obj, lab


def surfel_radii(points: np.ndarray, k: int, lo: float, hi: float) -> np.ndarray:
    """Distance of each point to its ``k``-th nearest other point, clamped to ``[lo, hi]`` (``[N]``)."""
    from scipy.spatial import cKDTree

    n = len(points)
    if n < 2:
        return np.full(n, lo)
    kk = min(k, n - 1)
    d, _ = cKDTree(points).query(points, k=kk + 1)
    return np.clip(d[:, kk], lo, hi)


def fuse_frames(frames: Frame | Sequence[Frame], cam: CameraCfg, cfg: FusionCfg = FusionCfg()) -> SurfelMap:
    """TSDF-fuse depth frames into a labelled surfel map.

    Args:
        frames: a :class:`Frame` (``[H, W]`` or batched ``[F, H, W]``) or a list of them; ``pose`` is
            camera-to-world ``[4, 4]`` per frame (optical frame), ``object_id`` / ``part_label`` per pixel.
        cam: the camera of all frames.
        cfg: settings.

    Returns:
        The :class:`SurfelMap` (CPU, float32 geometry).

    Raises:
        ValueError: no frames, bad shapes, no valid depth, or no surface extracted.
    """
    import open3d as o3d
    from scipy.spatial import cKDTree

    fr = stack_frames(frames, cam)
    dmin = cam.min_range if cfg.depth_min is None else cfg.depth_min
    dmax = cam.max_range if cfg.depth_max is None else cfg.depth_max
    depth = fr.depth.float().cpu()
    depth = torch.where((depth >= dmin) & (depth <= dmax), depth, 0.0)
    if not bool((depth > 0).any()):
        raise ValueError("no valid depth in the frames")
    if not bool(torch.isfinite(fr.pose).all()):
        raise ValueError("non-finite poses")

    dev = o3d.core.Device("CPU:0")
    f32 = o3d.core.float32
    vbg = o3d.t.geometry.VoxelBlockGrid(attr_names=("tsdf", "weight"), attr_dtypes=(f32, f32),
                                        attr_channels=((1), (1)), voxel_size=cfg.voxel_size,
                                        block_resolution=cfg.block_resolution, block_count=cfg.block_count,
                                        device=dev)
    K = o3d.core.Tensor(cam.intrinsic_matrix(torch.float64).numpy())
    for i in range(depth.shape[0]):
        if not bool((depth[i] > 0).any()):
            continue
        img = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(depth[i].numpy()[..., None])))
        E = o3d.core.Tensor(np.ascontiguousarray(np.linalg.inv(fr.pose[i].double().cpu().numpy())))
        blocks = vbg.compute_unique_block_coordinates(img, K, E, 1.0, dmax, cfg.trunc_voxels)
        vbg.integrate(blocks, img, K, E, 1.0, dmax, cfg.trunc_voxels)
    try:  # Open3D keeps weight > threshold and raises on an empty result
        pcd = vbg.extract_point_cloud(weight_threshold=cfg.min_weight - 0.5)
    except RuntimeError as e:
        raise ValueError(f"no surface extracted from the TSDF ({e})") from None
    pts = pcd.point.positions.numpy().astype(np.float64)
    nrm = pcd.point.normals.numpy().astype(np.float64)
    keep = np.isfinite(pts).all(1) & np.isfinite(nrm).all(1) & (np.linalg.norm(nrm, axis=1) > 1e-12)
    if cfg.bounds is not None:
        lo, hi = np.asarray(cfg.bounds[0]), np.asarray(cfg.bounds[1])
        keep &= ((pts >= lo) & (pts <= hi)).all(1)
    pts, nrm = pts[keep], nrm[keep]
    order = np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0]))  # the hash map's order varies from run to run
    pts, nrm = pts[order], nrm[order]
    if len(pts) == 0:
        raise ValueError("no surface points left after filtering")
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)

    v = cfg.voxel_size
    lo_r = 0.5 * v if cfg.min_radius is None else cfg.min_radius
    hi_r = 4.0 * v if cfg.max_radius is None else cfg.max_radius
    radii = surfel_radii(pts, cfg.radius_k, lo_r, hi_r)

    src, src_obj, src_lab = labelled_pixels(fr, cam, cfg.pixel_stride, (dmin, dmax))
    k = min(cfg.label_k, len(src))
    dist, idx = cKDTree(src.numpy()).query(pts, k=k)
    dist, idx = torch.from_numpy(dist.reshape(len(pts), k)), torch.from_numpy(idx.reshape(len(pts), k))
    max_d = 2.0 * v if cfg.label_max_dist is None else cfg.label_max_dist
    obj, lab = vote_labels(src_obj[idx], src_lab[idx], dist > max_d)

    return SurfelMap(torch.from_numpy(pts).float(), torch.from_numpy(nrm).float(), torch.from_numpy(radii).float(),
                     obj, lab)
