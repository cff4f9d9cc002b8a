"""Dense joint-space validation shared by the optimiser and the sampling planner.

A path is a polyline of waypoints ``[N, 6]``; :func:`densify` inserts points so that no joint moves more than
``step`` between two consecutive ones, and :func:`validate_paths` checks every dense point against the joint
limits and every dense segment with :meth:`~bishtorch.plan.collision.CollisionModel.segment_in_collision` (the
end points' clearances must cover the spheres' travel, so what lies between two checked points is covered
too). Nothing that fails here is ever returned as a plan.
"""

import math

import torch
from torch import Tensor

from bishtorch.plan.collision import CollisionModel

__all__ = ["densify", "validate_paths", "path_valid"]


def densify(path: Tensor, step: float = math.radians(1.0)) -> Tensor:
    """``[N, 6]`` waypoints -> ``[M, 6]`` with ``max |dq_j| <= step`` between neighbours (ends kept)."""
    if path.shape[0] < 2:
        return path.clone()
    d = path[1:] - path[:-1]  # [N-1, 6]
    n = torch.clamp(torch.ceil(d.abs().amax(-1) / step - 1e-9), min=1).long()  # sub-steps per segment
    seg = torch.repeat_interleave(torch.arange(d.shape[0], device=path.device), n)
    start = torch.cumsum(n, 0) - n
    k = torch.arange(int(n.sum()), device=path.device) - start[seg]
    t = (k.to(path.dtype) / n[seg].to(path.dtype))[:, None]
    return torch.cat([path[seg] + t * d[seg], path[-1:]])


def validate_paths(model: CollisionModel, paths: list[Tensor], step: float = math.radians(1.0)) -> Tensor:
    """``P`` waypoint paths ``[N_p, 6]`` -> ``[P]`` bool: every dense point inside the limits, every dense point
    and segment collision-free (one batched collision call for all of them)."""
    if not paths:
        return torch.zeros(0, dtype=torch.bool)
    dense = [densify(p, step) for p in paths]
    q = torch.cat(dense).to(dtype=model.robot.dtype, device=model.robot.device)
    sizes = torch.tensor([d.shape[0] for d in dense], device=q.device)
    owner = torch.repeat_interleave(torch.arange(len(dense), device=q.device), sizes)
    bad = ~model.robot.within_limits(q, tol=1e-6)
    if q.shape[0] > 1:
        seg_bad = model.segment_in_collision(q)  # [M-1]; segments across two paths are ignored
        same = owner[1:] == owner[:-1]
        bad[:-1] |= seg_bad & same
        bad |= model.in_collision(q) if bool((sizes == 1).any()) else torch.zeros_like(bad)
    else:
        bad |= model.in_collision(q)
    nbad = torch.zeros(len(dense), dtype=torch.long, device=q.device).index_add_(0, owner, bad.long())
    return (nbad == 0).to(paths[0].device)


def path_valid(model: CollisionModel, path: Tensor, step: float = math.radians(1.0)) -> bool:
    """One path: :func:`validate_paths` for a single ``[N, 6]``."""
    return bool(validate_paths(model, [path], step)[0])
