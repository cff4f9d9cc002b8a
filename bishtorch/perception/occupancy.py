"""Occupancy grid (unknown / free / occupied) at ``R_octree`` over a workspace box, from depth frames.

A dense torch stand-in for the paper's OctoMap (Table I: ``R_octree = 2 cm``), with OctoMap's update rule
(``insertPointCloud`` with the sensor origin): per frame, every voxel crossed by a ray before its end point
gets one "miss", every voxel holding an end point gets one "hit" (a hit wins over a miss of the same frame),
the log-odds are clamped, and voxels never updated stay unknown.

Ray traversal (documented approximation of OctoMap's exact 3-D DDA): each ray is sampled at distances
``s = 0, h, 2h, ... < L`` from the optical centre, ``h = step_fraction * resolution`` (half a voxel by
default), ``L`` = distance to the back-projected pixel; the voxels of the samples are "free". A sampled ray can
skip a voxel it only clips at a corner (by less than ``h`` of path), never marks one it does not cross. All
rays of a frame are processed as tensors, clipped to the box (samples outside it change nothing) and chunked
to at most ``max_samples`` samples per step.
"""

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from bishtorch.sensor.camera import CameraCfg, backproject, transform_points

__all__ = ["UNKNOWN", "FREE", "OCCUPIED", "OccupancyCfg", "OccupancyGrid", "build_occupancy", "logit"]

UNKNOWN, FREE, OCCUPIED = -1, 0, 1


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class OccupancyCfg:
    """Occupancy grid settings (metres, world frame).

    Attributes:
        lo, hi: workspace box corners; the grid has ``ceil((hi - lo) / resolution)`` voxels per axis.
        resolution: voxel edge (paper Table I: ``R_octree = 2 cm``).
        p_hit, p_miss: OctoMap's customary sensor model (hit 0.7, miss 0.4).
        p_min, p_max: clamping of the occupancy probability (0.12, 0.97).
        p_occupied: occupied when the probability is above this (0.5), else free (when observed).
        step_fraction: ray sampling step in voxels (0.5 = half-voxel steps).
        depth_min, depth_max: depth interval used; ``None`` = the camera's range.
        clear_no_return: pixels without a return clear their ray up to ``depth_max`` (off: they change nothing).
            Returns beyond ``depth_max`` always clear up to ``depth_max``; returns nearer than ``depth_min`` are
            ignored.
        ray_stride: free-space rays from every ``ray_stride``-th pixel row and column only (end points are
            always inserted from all pixels). At 2 cm voxels an Astra-S pixel covers ~1-3 mm, so a stride of
            4-8 still sends several rays through every voxel at a fraction of the cost.
        max_samples: ray samples per tensor step (memory bound).
    """

    lo: tuple[float, float, float] = (0.55, -0.5, -0.02)
    hi: tuple[float, float, float] = (1.35, 0.5, 0.5)
    resolution: float = 0.02
    p_hit: float = 0.7
    p_miss: float = 0.4
    p_min: float = 0.12
    p_max: float = 0.97
    p_occupied: float = 0.5
    step_fraction: float = 0.5
    depth_min: float | None = None
    depth_max: float | None = None
    clear_no_return: bool = False
    ray_stride: int = 1
    max_samples: int = 2**22

    def __post_init__(self):
        if self.resolution <= 0 or not 0 < self.step_fraction <= 1 or self.ray_stride < 1:
            raise ValueError("need resolution > 0, 0 < step_fraction <= 1 and ray_stride >= 1")
        if any(h <= lo for lo, h in zip(self.lo, self.hi, strict=True)):
            raise ValueError(f"empty workspace box {self.lo} .. {self.hi}")
        if not (0 < self.p_min <= self.p_miss < 0.5 < self.p_hit <= self.p_max < 1):
            raise ValueError("need 0 < p_min <= p_miss < 0.5 < p_hit <= p_max < 1")

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(max(1, math.ceil((h - lo) / self.resolution - 1e-9)) for lo, h in zip(self.lo, self.hi,
                                                                                          strict=True))


class OccupancyGrid:
    """Dense log-odds grid ``[X, Y, Z]`` over ``cfg.lo .. cfg.lo + shape * resolution``.

    Attributes:
        cfg: settings.
        logodds: ``[X, Y, Z]`` float log-odds (dtype / device of the grid).
        observed: ``[X, Y, Z]`` bool, voxels updated at least once.
    """

    def __init__(self, cfg: OccupancyCfg = OccupancyCfg(), dtype: torch.dtype = torch.float32, device=None):
        self.cfg = cfg
        self.logodds = torch.zeros(cfg.shape, dtype=dtype, device=device)
        self.observed = torch.zeros(cfg.shape, dtype=torch.bool, device=device)
        self._l_hit, self._l_miss = logit(cfg.p_hit), logit(cfg.p_miss)
        self._l_min, self._l_max, self._l_occ = logit(cfg.p_min), logit(cfg.p_max), logit(cfg.p_occupied)

    @property
    def dtype(self) -> torch.dtype:
        return self.logodds.dtype

    @property
    def device(self) -> torch.device:
        return self.logodds.device

    @property
    def origin(self) -> Tensor:
        """``[3]`` the grid's lower corner."""
        return torch.tensor(self.cfg.lo, dtype=self.dtype, device=self.device)

    def voxel_index(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """``points [*, 3]`` -> ``(linear index [*] int64, inside [*] bool)`` (index 0 where outside)."""
        ijk = torch.floor((points.to(self.dtype) - self.origin) / self.cfg.resolution).long()
        n = torch.tensor(self.logodds.shape, device=self.device)
        inside = ((ijk >= 0) & (ijk < n)).all(-1)
        ijk = torch.where(inside[..., None], ijk, 0)
        lin = (ijk[..., 0] * n[1] + ijk[..., 1]) * n[2] + ijk[..., 2]
        return lin, inside

    def centers(self) -> Tensor:
        """``[X, Y, Z, 3]`` voxel centres."""
        ax = [(torch.arange(n, dtype=self.dtype, device=self.device) + 0.5) * self.cfg.resolution + lo
              for n, lo in zip(self.logodds.shape, self.cfg.lo, strict=True)]
        return torch.stack(torch.meshgrid(*ax, indexing="ij"), -1)

    def states(self) -> Tensor:
        """``[X, Y, Z]`` int8 states (:data:`UNKNOWN`, :data:`FREE`, :data:`OCCUPIED`)."""
        s = torch.where(self.logodds > self._l_occ, OCCUPIED, FREE).to(torch.int8)
        return torch.where(self.observed, s, torch.tensor(UNKNOWN, dtype=torch.int8, device=self.device))

    def state(self, points: Tensor) -> Tensor:
        """State of the voxel holding each point.

        Args:
            points: ``[P, 3]`` (or ``[*, 3]``) world points, any float dtype / device.

        Returns:
            ``[P]`` int8 on the points' device; points outside the box are :data:`UNKNOWN`.
        """
        if points.shape[-1] != 3:
            raise ValueError(f"points must be [..., 3], got {tuple(points.shape)}")
        lin, inside = self.voxel_index(points.to(self.device))
        s = self.states().reshape(-1)[lin]
        return torch.where(inside, s, torch.tensor(UNKNOWN, dtype=torch.int8, device=self.device)).to(points.device)

    def probability(self) -> Tensor:
        """``[X, Y, Z]`` occupancy probabilities (0.5 where unknown)."""
        return torch.sigmoid(self.logodds)

    def integrate(self, depth: Tensor, pose: Tensor, cam: CameraCfg) -> "OccupancyGrid":
        """Insert depth frames (in order, one OctoMap scan each).

        Args:
            depth: ``[H, W]`` or ``[F, H, W]`` z-depth [m], ``0`` = no return.
            pose: ``[4, 4]`` or ``[F, 4, 4]`` camera-to-world poses.
            cam: the camera.

        Returns:
            ``self`` (updated in place).
        """
        depth, pose = _check_frames(depth, pose, cam)
        for i in range(depth.shape[0]):
            free, occ = self.scan_masks(depth[i], pose[i], cam)
            self.update(free, occ)
        return self

    def update(self, free: Tensor, occupied: Tensor) -> None:
        """One scan's update from flat ``[X*Y*Z]`` bool masks (a hit wins over a miss)."""
        lo = self.logodds.view(-1)
        free = free & ~occupied
        lo += free.to(self.dtype) * self._l_miss + occupied.to(self.dtype) * self._l_hit
        lo.clamp_(self._l_min, self._l_max)
        self.observed.view(-1).logical_or_(free | occupied)

    def scan_masks(self, depth: Tensor, pose: Tensor, cam: CameraCfg) -> tuple[Tensor, Tensor]:
        """Voxels crossed ("free") and hit ("occupied") by the rays of one frame, flat ``[X*Y*Z]`` bool."""
        cfg = self.cfg
        dmin = cam.min_range if cfg.depth_min is None else cfg.depth_min
        dmax = cam.max_range if cfg.depth_max is None else cfg.depth_max
        d = depth.to(device=self.device, dtype=self.dtype)
        T = pose.to(device=self.device, dtype=self.dtype)
        hit = (d >= dmin) & (d <= dmax)
        # Ray length: the return; returns beyond the range clear up to depth_max (OctoMap's maxrange);
        # no-return pixels clear up to depth_max only with clear_no_return; returns closer than depth_min skip.
        clear = (d > dmax) | ((d <= 0) & cfg.clear_no_return)
        d_ray = torch.where(hit, d, torch.where(clear, torch.full_like(d, dmax), torch.zeros_like(d)))
        ends = transform_points(T, backproject(d_ray, cam))                     # [H, W, 3]
        cast = d_ray > 0
        if cfg.ray_stride > 1:
            sub = torch.zeros_like(cast)
            sub[::cfg.ray_stride, ::cfg.ray_stride] = True
            cast &= sub
        ends, hit, cast = ends.reshape(-1, 3), hit.reshape(-1), cast.reshape(-1)
        origin = T[:3, 3]
        n_vox = self.logodds.numel()
        free = torch.zeros(n_vox, dtype=torch.bool, device=self.device)
        occ = torch.zeros(n_vox, dtype=torch.bool, device=self.device)
        lin, inside = self.voxel_index(ends[hit])
        occ[lin[inside]] = True
        ends = ends[cast]
        if ends.shape[0] == 0:
            return free, occ
        vec = ends - origin
        length = torch.linalg.vector_norm(vec, dim=-1)                          # [R]
        unit = vec / length[:, None]
        h = cfg.step_fraction * cfg.resolution
        # Only the samples inside the box matter: clip each ray to it (slab test, one step of slack per side);
        # samples stay at the multiples k * h of the unclipped ray.
        box_lo = self.origin
        box_hi = box_lo + torch.tensor(self.logodds.shape, dtype=self.dtype, device=self.device) * cfg.resolution
        tiny = torch.finfo(self.dtype).tiny
        u_safe = torch.where(unit.abs() < tiny, torch.full_like(unit, tiny), unit)
        t1, t2 = (box_lo - origin) / u_safe, (box_hi - origin) / u_safe
        t_in = torch.minimum(t1, t2).amax(-1).clamp(min=0.0)
        t_out = torch.minimum(torch.maximum(t1, t2).amin(-1), length)
        k0 = torch.floor(t_in / h).long() - 1
        k1 = torch.ceil(t_out / h).long() + 1
        n = (k1 - k0).clamp(min=0)
        live = (t_out >= t_in) & (n > 0)
        unit, length, k0, n = unit[live], length[live], k0[live].clamp(min=0), n[live]
        if unit.shape[0] == 0:
            return free, occ
        n_steps = int(n.max())
        j = torch.arange(n_steps, device=self.device)
        per = max(1, cfg.max_samples // n_steps)
        nx, ny, nz = self.logodds.shape
        o_v = ((origin - box_lo) / cfg.resolution).tolist()                    # origin in voxel units
        u_v = unit / cfg.resolution
        lin_dtype = self.dtype if self.logodds.numel() <= 2**24 else torch.float64
        for r0 in range(0, unit.shape[0], per):
            sl = slice(r0, r0 + per)
            s = (k0[sl, None] + j).to(self.dtype) * h                             # [r, S] sample distances
            keep = (s < length[sl, None]) & (j < n[sl, None])
            lin = torch.zeros_like(s, dtype=lin_dtype)                          # exact integers in float
            for a, size in enumerate((nx, ny, nz)):   # per axis: floor(o + u s) in voxel units, [r, S]
                c = torch.floor(o_v[a] + u_v[sl, a:a + 1] * s)
                keep &= (c >= 0) & (c < size)
                lin = lin * size + c
            free[lin[keep].long()] = True
        return free, occ


def _check_frames(depth: Tensor, pose: Tensor, cam: CameraCfg) -> tuple[Tensor, Tensor]:
    depth = torch.as_tensor(depth)
    pose = torch.as_tensor(pose)
    if depth.dim() == 2:
        depth = depth[None]
    if pose.dim() == 2:
        pose = pose[None]
    if depth.dim() != 3 or depth.shape[0] == 0:
        raise ValueError(f"depth must be [H, W] or [F, H, W] with F >= 1, got {tuple(depth.shape)}")
    if tuple(depth.shape[-2:]) != (cam.height, cam.width):
        raise ValueError(f"depth is {tuple(depth.shape[-2:])}, camera is {(cam.height, cam.width)}")
    if pose.dim() != 3 or tuple(pose.shape[-2:]) != (4, 4) or pose.shape[0] != depth.shape[0]:
        raise ValueError(f"pose must be [4, 4] per frame, got {tuple(pose.shape)} for {depth.shape[0]} frames")
    return depth, pose


def build_occupancy(depth: Tensor, pose: Tensor, cam: CameraCfg, cfg: OccupancyCfg = OccupancyCfg()) -> OccupancyGrid:
    """New grid (dtype / device of ``depth``; float64 depth keeps float64) with the frames inserted."""
    depth = torch.as_tensor(depth)
    dtype = depth.dtype if depth.dtype in (torch.float32, torch.float64) else torch.float32
    return OccupancyGrid(cfg, dtype, depth.device).integrate(depth, pose, cam)
