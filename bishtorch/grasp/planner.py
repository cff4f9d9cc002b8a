"""Part-targeted grasp planning: GPD-style candidates on one part, scored and ranked (paper section III-E).

>>> import torch
>>> from bishtorch.grasp import plan_grasps
>>> th = torch.rand(400) * 6.283
>>> pts = torch.stack([0.02 * th.cos(), 0.02 * th.sin(), torch.rand(400) * 0.1], -1)
>>> nrm = torch.stack([th.cos(), th.sin(), torch.zeros(400)], -1)
>>> plan = plan_grasps(pts, nrm, torch.ones(400, dtype=torch.bool))
>>> bool((plan.scores[:-1] >= plan.scores[1:]).all())
True
"""

from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.grasp.candidates import CandidateCfg, GraspError, Grasps, generate_grasps
from bishtorch.grasp.hand import HandCfg
from bishtorch.grasp.quality import AnalyticScorer, GraspScorer, QualityCfg
from bishtorch.sensor.frames import SurfelMap

__all__ = ["GraspPlan", "plan_grasps", "part_mask", "plan_grasps_on_map"]


class GraspPlan(NamedTuple):
    """Grasps sorted by decreasing score (``scores [G]``); ``grasps.stage_counts`` tells where the rest failed."""

    grasps: Grasps
    scores: Tensor


def plan_grasps(points: Tensor, normals: Tensor, target: Tensor, hand: HandCfg = HandCfg(),
                cfg: CandidateCfg = CandidateCfg(), scorer: GraspScorer | None = None,
                part_name: str = "target") -> GraspPlan:
    """Candidates on ``target [N]`` (bool) of the scene ``points, normals [N, 3]``, ranked by ``scorer``
    (default :class:`AnalyticScorer` with :class:`QualityCfg` defaults).

    Raises:
        GraspError: no point of the part.
    """
    grasps = generate_grasps(points, normals, target, hand, cfg, part_name)
    scorer = scorer or AnalyticScorer(hand, QualityCfg())
    scores = scorer(grasps, points, normals, target) if len(grasps) else points.new_zeros(0)
    order = torch.argsort(scores, descending=True, stable=True)
    return GraspPlan(grasps.select(order), scores[order])


def part_mask(surfels: SurfelMap, part: int, object_id: int | None = None) -> Tensor:
    """``[N]`` bool: surfels labelled ``part`` (of object ``object_id`` when given)."""
    mask = surfels.part_label == part
    return mask if object_id is None else mask & (surfels.object_id == object_id)


def plan_grasps_on_map(surfels: SurfelMap, part: int, object_id: int | None = None, hand: HandCfg = HandCfg(),
                       cfg: CandidateCfg = CandidateCfg(), scorer: GraspScorer | None = None) -> GraspPlan:
    """:func:`plan_grasps` on a fused :class:`~bishtorch.sensor.frames.SurfelMap` (collisions: every surfel)."""
    name = f"{part}" if object_id is None else f"{part} of object {object_id}"
    mask = part_mask(surfels, part, object_id)
    if not bool(mask.any()):
        raise GraspError(f"no point of part {name}")
    return plan_grasps(surfels.points, surfels.normals, mask, hand, cfg, scorer, name)
