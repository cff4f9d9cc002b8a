"""The motion planner's collision world of a scanned scene (:func:`collision_world`).

The fitted table plane, tested exactly against the links' cells, stands for the table layer of the grid; the
occupancy grid's other occupied **and unknown** voxels are obstacles (the paper's MoveIt setup), minus the voxels
closer than ``2 R_octree`` to a point of the target object (so the grasp is not a collision with the object
itself) and minus the volume the robot itself swept along the scan path (its collision spheres at the scan
configurations and between them, padded so that the scan configurations validate; a MoveIt-style self filter: the
arm occupied that space while scanning, so nothing else can be there). Without the second clearing the start
configuration lies in the unknown space around the camera's own body and no plan can start.
"""

import math

import torch
from torch import Tensor

from bishtorch.perception.occupancy import OCCUPIED, OccupancyGrid
from bishtorch.plan.collision import (
    CollisionModel,
    DistanceField,
    LinkSpheres,
    clear_near_points,
    fit_link_spheres,
    obstacle_mask,
)
from bishtorch.plan.validate import densify
from bishtorch.robot.kinematics import Robot
from bishtorch.task.settings import TaskCfg

__all__ = ["clear_spheres", "collision_world"]


_SPHERES: dict[int, LinkSpheres] = {}


def _spheres(robot: Robot) -> LinkSpheres:
    key = hash(robot.urdf_text)
    if key not in _SPHERES:
        _SPHERES[key] = fit_link_spheres(robot.urdf_text)
    return _SPHERES[key]


def clear_spheres(mask: Tensor, lo, resolution: float, centers: Tensor, radii: Tensor, bin_size: float = 0.01
                  ) -> Tensor:
    """Remove the obstacle voxels whose centre lies within a sphere.

    Spheres are grouped by radius (``bin_size`` bins, each group cleared with its largest radius); per group,
    one Euclidean distance transform of the voxels holding a centre (on a grid padded so that centres just
    outside still count), the voxels closer than ``radius + sqrt(3) / 2 * resolution`` (the centre's offset
    from its voxel's centre) are cleared: a superset of the exact sphere test.

    Args:
        mask: ``[X, Y, Z]`` bool obstacles (CPU).
        lo: grid lower corner; resolution: voxel edge [m].
        centers: ``[M, K, 3]`` (or ``[P, 3]`` with ``radii [P]``) sphere centres, grid frame.
        radii: ``[K]`` (or ``[P]``) radii [m].

    Returns:
        A new ``[X, Y, Z]`` bool mask.
    """
    import numpy as np
    from scipy.ndimage import distance_transform_edt

    out = mask.clone().cpu()
    c = centers.detach().cpu().double().reshape(-1, centers.shape[-1] if centers.dim() > 1 else 3)
    r = radii.detach().cpu().double().flatten()
    if centers.dim() == 3:
        r = r.expand(centers.shape[0], -1).reshape(-1)
    if c.shape[0] == 0:
        return out
    n = np.array(mask.shape)
    lo_t = np.asarray(lo, np.float64)
    key = np.round(r.numpy() / bin_size)
    m = out.numpy()
    for k in np.unique(key):
        sel = key == k
        rad = float(r.numpy()[sel].max()) + math.sqrt(3) / 2 * resolution
        pad = int(math.ceil(rad / resolution)) + 1
        ijk = np.floor((c.numpy()[sel] - lo_t) / resolution).astype(np.int64) + pad
        shape = n + 2 * pad
        ok = ((ijk >= 0) & (ijk < shape)).all(1)
        if not ok.any():
            continue
        seeds = np.ones(shape, bool)
        seeds[tuple(ijk[ok].T)] = False
        d = distance_transform_edt(seeds, sampling=resolution)[pad:pad + n[0], pad:pad + n[1], pad:pad + n[2]]
        m &= ~(d <= rad)
    return torch.from_numpy(m).to(mask.device)


def collision_world(grid: OccupancyGrid, robot: Robot, target_points: Tensor | None = None,
                    q_scan: Tensor | None = None, cfg: TaskCfg = TaskCfg(), plane: Tensor | None = None,
                    map_points: Tensor | None = None) -> CollisionModel:
    """The motion planner's world (module docstring): unknown + occupied voxels of ``grid``, cleared within
    ``clear_radius`` (default ``2 R_octree``) of ``target_points [P, 3]`` and, when ``cfg.clear_robot``, within
    the robot's padded spheres along ``q_scan [F, 6]`` (the scan path's joint states). With ``plane [4]`` (the
    fitted table plane ``a x + b y + c z + d = 0``, unit normal up) and ``cfg.table_plane``, the voxels of the
    table layer (centres within one voxel of the plane) that hold no map point of ``map_points [N, 3]`` higher
    than ``cfg.table_keep_height`` are replaced by the plane itself, tested exactly against the links' cells
    (``plane=`` of :class:`~bishtorch.plan.collision.CollisionModel`). Returns the
    :class:`~bishtorch.plan.collision.CollisionModel` in the robot's dtype / device."""
    spheres = _spheres(robot)
    res = grid.cfg.resolution
    mask = ((grid.states() == OCCUPIED) if cfg.unknown_free else obstacle_mask(grid)).cpu()
    if target_points is not None and target_points.numel():
        radius = 2 * res if cfg.clear_radius is None else cfg.clear_radius
        mask = clear_near_points(mask, grid.cfg.lo, res, target_points.detach().cpu().reshape(-1, 3), radius)
    empty = DistanceField(torch.full((2, 2, 2), 10.0, dtype=robot.dtype), grid.cfg.lo, res)
    probe = CollisionModel(robot, empty, cfg.collision, spheres)
    if cfg.clear_robot and q_scan is not None and q_scan.numel():
        q = q_scan.detach().to(dtype=robot.dtype, device=robot.device).reshape(-1, 6)
        q = densify(q, math.radians(cfg.robot_clear_step_deg))
        with torch.no_grad():
            c = probe.sphere_centers(q).cpu().double()                     # [M, K, 3]
        margin = (probe.voxel_radius + 2 * res) if cfg.robot_clear_margin is None else cfg.robot_clear_margin
        mask = clear_spheres(mask, grid.cfg.lo, res, c, probe.radii.detach().cpu().double() + margin)
    height = None
    if cfg.table_plane and plane is not None:
        pl = plane.detach().cpu().double().flatten()
        centres = grid.centers().cpu().double()
        height = centres @ pl[:3] + pl[3]                                   # [X, Y, Z] signed height
        layer = height.abs() < res
        if map_points is not None and map_points.numel():
            mp = map_points.detach().cpu().double().reshape(-1, 3)
            mp = mp[(mp @ pl[:3] + pl[3]) > cfg.table_keep_height]
            ijk = torch.floor((mp - torch.tensor(grid.cfg.lo, dtype=torch.float64)) / res).long()
            n = torch.tensor(mask.shape)
            ok = ((ijk >= 0) & (ijk < n)).all(1)
            held = torch.zeros(mask.shape, dtype=torch.bool)
            held[tuple(ijk[ok].T)] = True
            layer &= ~held
        mask = mask & ~layer
    field_ = DistanceField.from_mask(mask.to(grid.device), grid.cfg.lo, res, robot.dtype)
    field_ = DistanceField(field_.dist.to(robot.device), grid.cfg.lo, res)
    # the plane stands for the table layer, which lies in the grid's x-y extent
    xy = (grid.cfg.lo[:2], [lo + n * res for lo, n in zip(grid.cfg.lo[:2], mask.shape[:2], strict=True)])
    return CollisionModel(robot, field_, cfg.collision, spheres, plane=None if height is None else pl, plane_xy=xy)
