"""Analytic grasp quality without a learned network (reference_notes B.3, B.5), and the scorer protocol.

For each grasp the scene points in its closing region (hand frame, :mod:`bishtorch.grasp.hand`:
``0 < x < hand_depth``, ``|y| < aperture / 2``, ``|z| < hand_height / 2``) are split into the two contact
zones: points within ``extremal_thresh`` of the smallest (left finger) and largest (right finger) ``y``
(GPD ``antipodal.cpp``). With the friction cone half-angle ``theta = atan(friction_coef)`` the terms are:

- ``antipodal`` in [0, 1]: per zone the mean of ``clamp((cos(n, f) - cos theta) / (1 - cos theta), 0, 1)``,
  where ``f`` is the outward direction facing that finger (``-y`` left, ``+y`` right); the geometric mean of
  the two zones (1: every contact normal faces its finger, 0: one zone has no normal inside the cone).
- ``force_closure`` in [-1, 1]: Nguyen's two-finger test on the zone centroids and mean normals: margin
  ``(theta - max(angle(-n_l, d), angle(n_r, d))) / theta`` with ``d`` the unit line from the left to the right
  contact; > 0 iff the contact line lies inside both friction cones.
- ``centring`` in [0, 1]: ``1 - |m| / (aperture / 2)``, ``m`` the midpoint of the lateral extent of the part
  points in the closing region (all closing points when no part is given).
- ``support`` in [0, 1]: ``min(1, min(v_l, v_r) / min_viable)``, ``v`` the zone points inside the cone.

``score = sum_k w_k term_k / sum_k w_k`` with the weights of :class:`QualityCfg` (default antipodal 0.4,
force closure 0.3, centring 0.15, support 0.15). ``full`` / ``half`` reproduce GPD's geometric label (FULL:
both zones have ``>= min_viable`` viable points inside the overlap of their forward and vertical extents).
"""

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import torch
from torch import Tensor

from bishtorch.grasp.candidates import Grasps, _radius_pairs, hand_local_points
from bishtorch.grasp.hand import HandCfg

__all__ = ["QualityCfg", "GraspQuality", "GraspScorer", "AnalyticScorer", "grasp_quality", "closing_region"]


@dataclass(frozen=True)
class QualityCfg:
    """Quality settings.

    Attributes:
        friction_coef: Coulomb friction coefficient ``mu``; cone half-angle ``atan(mu)`` (default ``tan 20 deg``,
            GPD's ``friction_coeff`` of 20 degrees).
        extremal_thresh: contact-zone depth along the closing direction [m] (GPD: 3 mm).
        min_viable: viable points per side for GPD's FULL label and full support (GPD ``min_viable``).
        w_antipodal, w_force_closure, w_centring, w_support: weights of the score.
        chunk_elements: upper bound on the elements of one intermediate tensor.
    """

    friction_coef: float = math.tan(math.radians(20.0))
    extremal_thresh: float = 0.003
    min_viable: int = 6
    w_antipodal: float = 0.4
    w_force_closure: float = 0.3
    w_centring: float = 0.15
    w_support: float = 0.15
    chunk_elements: int = 1 << 22

    def __post_init__(self):
        if self.friction_coef <= 0 or self.extremal_thresh < 0 or self.min_viable < 1:
            raise ValueError("friction_coef > 0, extremal_thresh >= 0 and min_viable >= 1 are required")
        if min(self.w_antipodal, self.w_force_closure, self.w_centring, self.w_support) < 0 or sum(
                (self.w_antipodal, self.w_force_closure, self.w_centring, self.w_support)) <= 0:
            raise ValueError("weights must be >= 0 with a positive sum")


class GraspQuality(NamedTuple):
    """Per-grasp terms (``[G]`` each); see the module docstring."""

    score: Tensor
    antipodal: Tensor
    force_closure: Tensor
    centring: Tensor
    support: Tensor
    viable_left: Tensor
    viable_right: Tensor
    full: Tensor
    half: Tensor


@runtime_checkable
class GraspScorer(Protocol):
    """Anything that scores grasps: ``(grasps, points [N, 3], normals [N, 3], part_mask [N] | None) -> [G]``,
    higher is better (a learned scorer plugs in here)."""

    def __call__(self, grasps: Grasps, points: Tensor, normals: Tensor, part_mask: Tensor | None = None) -> Tensor:
        ...


def closing_region(poses: Tensor, points: Tensor, hand: HandCfg, chunk_elements: int = 1 << 22
                   ) -> tuple[Tensor, Tensor, Tensor]:
    """Scene points strictly inside each grasp's closing region.

    Args:
        poses: ``[G, 4, 4]`` ``world <- hand``; points: ``[N, 3]``.

    Returns:
        ``(grasp index [Q], point index [Q], hand-frame coordinates [Q, 3])`` of the ``Q`` inside pairs.
    """
    R, o = poses[:, :3, :3], poses[:, :3, 3]
    r = math.sqrt(hand.hand_depth**2 + (hand.aperture / 2) ** 2 + (hand.hand_height / 2) ** 2)
    gi, pi = _radius_pairs(o, points, r, chunk_elements)
    loc = hand_local_points(points, R, o, gi, pi)
    inside = (loc[:, 0] > 0) & (loc[:, 0] < hand.hand_depth) & (loc[:, 1].abs() < hand.aperture / 2) & (
        loc[:, 2].abs() < hand.hand_height / 2)
    return gi[inside], pi[inside], loc[inside]


def _seg(op: str, values: Tensor, index: Tensor, size: int, fill: float) -> Tensor:
    out = torch.full((size,), fill, dtype=values.dtype, device=values.device)
    return out.scatter_reduce_(0, index, values, op)


def grasp_quality(grasps: Grasps, points: Tensor, normals: Tensor, hand: HandCfg = HandCfg(),
                  cfg: QualityCfg = QualityCfg(), part_mask: Tensor | None = None) -> GraspQuality:
    """Analytic quality of each grasp (module docstring).

    Args:
        grasps: ``G`` grasps (their ``poses`` are used); points, normals: ``[N, 3]`` scene cloud;
        hand: the hand the grasps were planned for; part_mask: ``[N]`` bool target part (centring).

    Returns:
        :class:`GraspQuality` with ``[G]`` tensors.
    """
    G, dt, dev = len(grasps), points.dtype, points.device
    g, p, loc = closing_region(grasps.poses, points, hand, cfg.chunk_elements)
    R = grasps.poses[:, :3, :3]
    n_loc = hand_local_points(normals, R, torch.zeros_like(R[:, :, 0]), g, p)  # [Q, 3] normals in the hand frame
    y = loc[:, 1]
    ymin, ymax = _seg("amin", y, g, G, math.inf), _seg("amax", y, g, G, -math.inf)
    left = y < ymin[g] + cfg.extremal_thresh
    right = y > ymax[g] - cfg.extremal_thresh
    theta = math.atan(cfg.friction_coef)
    cos_t = math.cos(theta)
    viable_l, viable_r = left & (-n_loc[:, 1] > cos_t), right & (n_loc[:, 1] > cos_t)

    def zone_sum(values: Tensor, mask: Tensor) -> Tensor:
        v = values * mask.reshape(mask.shape + (1,) * (values.dim() - 1)).to(dt)
        return torch.zeros((G,) + values.shape[1:], dtype=dt, device=dev).index_add_(0, g, v)

    cnt_l, cnt_r = zone_sum(torch.ones_like(y), left), zone_sum(torch.ones_like(y), right)
    s_l = zone_sum(((-n_loc[:, 1] - cos_t) / (1 - cos_t)).clamp(0, 1), left) / cnt_l.clamp(min=1)
    s_r = zone_sum(((n_loc[:, 1] - cos_t) / (1 - cos_t)).clamp(0, 1), right) / cnt_r.clamp(min=1)
    antipodal = (s_l * s_r).sqrt()

    # Nguyen two-finger force closure on the zone centroids and mean normals.
    c_l = zone_sum(loc, left) / cnt_l.clamp(min=1)[:, None]
    c_r = zone_sum(loc, right) / cnt_r.clamp(min=1)[:, None]
    n_l = torch.nn.functional.normalize(zone_sum(n_loc, left), dim=-1)
    n_r = torch.nn.functional.normalize(zone_sum(n_loc, right), dim=-1)
    d = torch.nn.functional.normalize(c_r - c_l, dim=-1)
    ang_l = torch.acos((-n_l * d).sum(-1).clamp(-1, 1))
    ang_r = torch.acos((n_r * d).sum(-1).clamp(-1, 1))
    has_two = (cnt_l > 0) & (cnt_r > 0) & ((c_r - c_l).norm(dim=-1) > 0)
    force_closure = torch.where(has_two, ((theta - torch.maximum(ang_l, ang_r)) / theta).clamp(-1, 1),
                                torch.full_like(ang_l, -1.0))

    # Centring of the part (or of everything) in the closing region.
    sel = torch.ones_like(y, dtype=torch.bool) if part_mask is None else part_mask[p]
    pmin = _seg("amin", torch.where(sel, y, math.inf), g, G, math.inf)
    pmax = _seg("amax", torch.where(sel, y, -math.inf), g, G, -math.inf)
    mid = torch.where(torch.isfinite(pmin), (pmin + pmax) / 2, torch.full_like(pmin, math.inf))
    centring = (1 - mid.abs() / (hand.aperture / 2)).clamp(0, 1)

    v_l = zone_sum(torch.ones_like(y), viable_l).long()
    v_r = zone_sum(torch.ones_like(y), viable_r).long()
    support = (torch.minimum(v_l, v_r).to(dt) / cfg.min_viable).clamp(max=1)

    # GPD's FULL / HALF label: viable points inside the overlap of both zones' forward / vertical extents.
    def ext(op, col, mask, fill):
        return _seg(op, torch.where(mask, loc[:, col], fill), g, G, fill)

    top_x = torch.minimum(ext("amax", 0, viable_l, -math.inf), ext("amax", 0, viable_r, -math.inf))
    bot_x = torch.maximum(ext("amin", 0, viable_l, math.inf), ext("amin", 0, viable_r, math.inf))
    top_z = torch.minimum(ext("amax", 2, viable_l, -math.inf), ext("amax", 2, viable_r, -math.inf))
    bot_z = torch.maximum(ext("amin", 2, viable_l, math.inf), ext("amin", 2, viable_r, math.inf))
    in_ov = (loc[:, 0] >= bot_x[g]) & (loc[:, 0] <= top_x[g]) & (loc[:, 2] >= bot_z[g]) & (loc[:, 2] <= top_z[g])
    ov_l = zone_sum(torch.ones_like(y), viable_l & in_ov)
    ov_r = zone_sum(torch.ones_like(y), viable_r & in_ov)
    full = (ov_l >= cfg.min_viable) & (ov_r >= cfg.min_viable)
    half = (v_l > 0) | (v_r > 0)

    w = (cfg.w_antipodal, cfg.w_force_closure, cfg.w_centring, cfg.w_support)
    score = (w[0] * antipodal + w[1] * force_closure + w[2] * centring + w[3] * support) / sum(w)
    return GraspQuality(score, antipodal, force_closure, centring, support, v_l, v_r, full, half)


class AnalyticScorer:
    """:class:`GraspScorer` returning :func:`grasp_quality`'s ``score``."""

    def __init__(self, hand: HandCfg = HandCfg(), cfg: QualityCfg = QualityCfg()):
        self.hand, self.cfg = hand, cfg

    def __call__(self, grasps: Grasps, points: Tensor, normals: Tensor, part_mask: Tensor | None = None) -> Tensor:
        return grasp_quality(grasps, points, normals, self.hand, self.cfg, part_mask).score
