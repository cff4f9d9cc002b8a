"""Small planning worlds shared by the plan tests and the benchmark: a table top and axis-aligned boxes."""

import torch

from bishtorch.perception.occupancy import OccupancyCfg, OccupancyGrid
from bishtorch.plan.collision import CollisionCfg, CollisionModel, DistanceField, obstacle_mask
from bishtorch.robot.kinematics import Robot

# The scan path's last configuration (ScanPathCfg defaults): camera above the table's +y corner.
Q_SCAN_END = (-0.6497, 0.2558, -2.1516, -2.1547, -1.1454, 3.9594)
WALL = ((0.6, 0.0, 0.0), (1.3, 0.1, 0.45))  # between the scan end (y ~ +0.37) and the goal (y = -0.2)


def box_grid(boxes=(), resolution: float = 0.04, table: bool = True, unknown=()) -> OccupancyGrid:
    """Grid over the default workspace, all observed and free except the table layer (voxel centres with
    ``z <= 0``), the ``boxes`` ``((x0, y0, z0), (x1, y1, z1))`` (occupied) and the ``unknown`` boxes."""
    g = OccupancyGrid(OccupancyCfg(resolution=resolution), dtype=torch.float64)
    c = g.centers()
    g.observed[:] = True
    g.logodds[:] = -2.0
    occ = c[..., 2] <= 0 if table else torch.zeros(g.logodds.shape, dtype=torch.bool)
    for lo, hi in boxes:
        occ |= ((c >= torch.tensor(lo, dtype=c.dtype)) & (c <= torch.tensor(hi, dtype=c.dtype))).all(-1)
    g.logodds[occ] = 2.0
    for lo, hi in unknown:
        g.observed[((c >= torch.tensor(lo, dtype=c.dtype)) & (c <= torch.tensor(hi, dtype=c.dtype))).all(-1)] = False
    return g


def down_pose(xyz, dtype=torch.float64) -> torch.Tensor:
    """``[4, 4]`` grasp_frame pose at ``xyz`` approaching straight down (z = -Z, y = -Y)."""
    T = torch.eye(4, dtype=dtype)
    T[:3, :3] = torch.tensor([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]], dtype=dtype)
    T[:3, 3] = torch.tensor(xyz, dtype=dtype)
    return T


def model_for(robot: Robot, grid: OccupancyGrid, clear_points=None,
              cfg: CollisionCfg = CollisionCfg()) -> CollisionModel:
    """Collision model of ``grid`` (obstacles: occupied + unknown, minus ``2 R_octree`` around ``clear_points``)."""
    field = DistanceField.from_grid(grid, clear_points, dtype=robot.dtype)
    return CollisionModel(robot, field, cfg)


__all__ = ["Q_SCAN_END", "WALL", "box_grid", "down_pose", "model_for", "obstacle_mask"]
