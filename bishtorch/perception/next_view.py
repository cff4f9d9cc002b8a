"""Next-best-view score on the occupancy grid: which camera pose sees most of the unknown voxels around a target.

Candidates (:func:`view_candidates`): look-at camera poses on spheres about the region's centre (``azimuths`` x
``elevations_deg`` x ``radii``). Targets (:func:`unknown_targets`): the centres of the UNKNOWN voxels in a box
(above ``z_min``), at most ``max_targets`` of them (an even stride through the list, so the result is
deterministic).

Score (:func:`view_scores`) of a pose: the sum over the targets it could see of ``decay ** u``, where a target is
seen when it projects into the image at a depth inside the camera's range and the segment from the optical centre
to it crosses no OCCUPIED voxel, and ``u`` is the number of UNKNOWN samples before it on that segment (an unknown
voxel in front hides what is behind it unless it turns out free; ``decay = 1`` counts every unoccluded target).
The segment is sampled every ``step_fraction`` voxels from the centre up to one voxel before the target (so the
target's own voxel is left out; samples outside the grid count as free); all candidates x targets x samples are
one batch of tensor lookups, chunked over the candidates. The slow twin is
:func:`bishtorch._reference.scene.view_scores_naive`.
"""

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from bishtorch.perception.occupancy import OCCUPIED, UNKNOWN, OccupancyGrid
from bishtorch.sensor.camera import CameraCfg, look_at, project

__all__ = ["NextViewCfg", "view_candidates", "unknown_targets", "view_scores"]


@dataclass(frozen=True)
class NextViewCfg:
    """Next-best-view settings (metres, degrees).

    Attributes:
        radii: camera distances from the region's centre (keep them inside the camera's depth range).
        azimuths: azimuths per ring, evenly spaced over 360 deg.
        margin: the region is the target's bounding box grown by this much on every side.
        max_targets: unknown voxels scored at most (an even stride through them).
        decay: weight factor per unknown sample in front of a target (module docstring).
        elevations_deg: elevations above the horizontal.
        chunk_elements: candidate x target x sample lookups per tensor step.
        step_fraction: segment sampling step in voxels.
    """

    radii: tuple[float, ...] = (0.5, 0.65)
    azimuths: int = 16
    margin: float = 0.1
    max_targets: int = 384
    decay: float = 0.7
    elevations_deg: tuple[float, ...] = (20.0, 40.0, 60.0)
    chunk_elements: int = 1 << 22
    step_fraction: float = 1.0

    def __post_init__(self):
        if not self.radii or not self.elevations_deg or self.azimuths < 1 or self.max_targets < 1:
            raise ValueError("need radii, elevations, azimuths >= 1 and max_targets >= 1")
        if not 0 < self.decay <= 1 or not 0 < self.step_fraction <= 1 or self.margin < 0:
            raise ValueError("need 0 < decay <= 1, 0 < step_fraction <= 1 and margin >= 0")


def view_candidates(center: Tensor, cfg: NextViewCfg = NextViewCfg()) -> Tensor:
    """``[C, 4, 4]`` look-at poses (``world <- camera_optical``) about ``center [3]``, ``C = len(radii) *
    len(elevations) * azimuths`` (radius slowest, azimuth fastest); dtype / device of ``center``."""
    c = center.reshape(3)
    az = torch.arange(cfg.azimuths, dtype=c.dtype, device=c.device) * (2 * math.pi / cfg.azimuths)
    eyes = []
    for r in cfg.radii:
        for el in cfg.elevations_deg:
            e = math.radians(el)
            eyes.append(torch.stack([torch.cos(az) * math.cos(e), torch.sin(az) * math.cos(e),
                                     torch.full_like(az, math.sin(e))], -1) * r + c)
    eyes = torch.cat(eyes)
    return look_at(eyes, c.expand_as(eyes))


def unknown_targets(grid: OccupancyGrid, lo: Tensor, hi: Tensor, z_min: float | None = None,
                    max_targets: int = 1024) -> Tensor:
    """``[U, 3]`` centres of the UNKNOWN voxels of ``grid`` inside the box ``lo [3] .. hi [3]`` (and above ``z_min``),
    at most ``max_targets`` (an even stride); the grid's dtype / device."""
    c = grid.centers()
    lo, hi = lo.to(c), hi.to(c)
    sel = (grid.states() == UNKNOWN) & ((c >= lo) & (c <= hi)).all(-1)
    if z_min is not None:
        sel &= c[..., 2] > z_min
    pts = c[sel]
    if pts.shape[0] > max_targets:
        pts = pts[torch.linspace(0, pts.shape[0] - 1, max_targets, device=pts.device).round().long()]
    return pts


def view_scores(grid: OccupancyGrid, poses: Tensor, targets: Tensor, cam: CameraCfg, cfg: NextViewCfg = NextViewCfg()
                ) -> Tensor:
    """Score of each camera pose (module docstring).

    Args:
        grid: the occupancy grid.
        poses: ``[C, 4, 4]`` ``world <- camera_optical``.
        targets: ``[U, 3]`` world points (e.g. :func:`unknown_targets`).
        cam: the camera (image size, focal lengths, depth range).
        cfg: settings (``decay``, ``step_fraction``, ``chunk_elements``).

    Returns:
        ``[C]`` scores in ``targets``' dtype, on ``poses``' device.
    """
    C, U = poses.shape[0], targets.shape[0]
    dt, dev = targets.dtype, poses.device
    if C == 0 or U == 0:
        return torch.zeros(C, dtype=dt, device=dev)
    poses, targets = poses.to(dtype=dt), targets.to(device=dev)
    res = grid.cfg.resolution
    states = grid.states().to(dev).reshape(-1)
    n = torch.tensor(grid.logodds.shape, device=dev)
    lo = torch.tensor(grid.cfg.lo, dtype=dt, device=dev)
    # frustum and range
    R, o = poses[:, :3, :3], poses[:, :3, 3]
    local = torch.einsum("cji,cuj->cui", R, targets[None] - o[:, None])       # [C, U, 3] camera frame
    uv, z = project(local, cam)
    seen = (z >= cam.min_range) & (z <= cam.max_range) & (uv[..., 0] >= 0) & (uv[..., 0] < cam.width) & (
        uv[..., 1] >= 0) & (uv[..., 1] < cam.height)
    vec = targets[None] - o[:, None]                                            # [C, U, 3]
    length = vec.norm(dim=-1)
    u_v = vec / (length.clamp(min=1e-12)[..., None] * res)                      # unit direction, voxel units
    o_v = (o - lo) / res                                                        # [C, 3] centre, voxel units
    h = cfg.step_fraction * res
    # samples before the segment enters the grid count as free: start at the entry (slab test), keeping the
    # samples at multiples of h from the centre
    tiny = torch.finfo(dt).tiny
    uu = torch.where(u_v.abs() < tiny, torch.full_like(u_v, tiny), u_v)
    t1, t2 = -o_v[:, None] / uu, (n.to(dt) - o_v[:, None]) / uu                # [C, U, 3] distances [m]
    k0 = ((torch.minimum(t1, t2).amax(-1) / h).floor().long() - 1).clamp(min=0)  # [C, U] first sample (1 slack)
    stop = length - res                                                         # up to one voxel before the target
    steps = ((stop / h).ceil().long() - k0).clamp(min=0)                        # [C, U] samples per segment
    out = torch.zeros(C, dtype=dt, device=dev)
    per = max(1, cfg.chunk_elements // (U * max(1, int(steps.max()))))
    log_decay = math.log(cfg.decay)
    for c0 in range(0, C, per):
        sl = slice(c0, c0 + per)
        S = max(1, int(steps[sl].max()))
        s = (k0[sl, :, None] + torch.arange(S, device=dev)).to(dt) * h          # [c, U, S] distances from the centre
        keep = s < stop[sl, :, None]                                            # before the target
        lin = torch.zeros(keep.shape, dtype=torch.int64, device=dev)
        for a in range(3):                       # per axis: floor(o + u s) in voxel units
            ca = torch.floor(o_v[sl, a, None, None] + u_v[sl, :, a, None] * s).long()
            keep &= (ca >= 0) & (ca < n[a])
            lin = lin * n[a] + ca
        st = states[torch.where(keep, lin, 0)]
        blocked = (keep & (st == OCCUPIED)).any(-1)                             # [c, U]
        u = (keep & (st == UNKNOWN)).sum(-1).to(dt)
        out[sl] = (torch.exp(u * log_decay) * (seen[sl] & ~blocked).to(dt)).sum(-1)
    return out
