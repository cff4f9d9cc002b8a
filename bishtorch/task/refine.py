"""Grasp refinement through the kinematics (beyond the paper): gradient steps on the best candidates.

:func:`refine_grasps` moves each grasp ``T_g`` (``world <- hand``) by a small rigid motion ``xi = (v, w)`` (hand
frame: ``T = T_g [exp(w^), v]``) together with two joint configurations, ``q_pre`` (the pre-grasp) and ``q_grasp``,
minimising one differentiable cost:

- **quality on the part**: ``-log(1 + n)``, ``n`` = soft count of the part's points in the closing region
  (product of sigmoids of the distances to the region's faces, width ``softness``), plus ``w_contact`` times the
  soft count of scene points inside the finger and palm boxes (the hand must not enter the cloud);
- **reach**: the squared IK residual (forward kinematics through pytorch-kinematics; ``|dp|^2 + rot_scale^2
  |R - R_goal|_F^2 / 2``, which is smooth at zero where the rotation vector's ``acos`` is not) of ``q_grasp`` on
  the grasp frame and of ``q_pre`` on the pre-grasp frame, plus the joint-limit hinge;
- **clearance**: the collision model's hinge (the occupancy distance field and the table plane,
  :meth:`~bishtorch.plan.collision.CollisionModel.collision_cost`) at ``q_pre`` and on the joint segment
  ``q_pre -> q_grasp``;
- **trust region**: ``|v|^2 / shift^2 + |w|^2 / turn^2``, so the grasp stays near the scored candidate.

The configurations start from batched IK (:func:`~bishtorch.plan.ik.solve_ik`; its best iterate where none
converged). The refined poses are only proposals: :func:`bishtorch.task.grasping.grasp_task` keeps those whose
hand boxes hold no scene point and whose closing region holds part points, and plans them with the same
validated motion planner as every other grasp.
"""

import time
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.grasp import HandCfg, to_gripper_frame
from bishtorch.plan.collision import CollisionModel
from bishtorch.plan.ik import IKCfg, solve_ik

__all__ = ["RefineCfg", "RefineResult", "refine_grasps"]


@dataclass(frozen=True)
class RefineCfg:
    """Refinement settings (metres, radians).

    Attributes:
        num_grasps: best candidates refined (each also turned half a turn about its approach).
        iters: Adam iterations; lr: its step.
        w_quality, w_contact, w_reach, w_clear, w_trust: cost weights (module docstring).
        shift, turn: trust-region scales of the pose change.
        softness: sigmoid width of the soft point counts [m].
        rot_scale: weight of the rotation residual [m / rad].
        approach_samples: configurations on the segment ``q_pre -> q_grasp`` in the clearance term.
        max_points: scene (and part) points in the soft counts at most (an even stride through those within reach
            of a grasp; the hard checks after the refinement use every point).
        ik: IK of the initial configurations (``frame`` is set to ``grasp_frame``).
    """

    num_grasps: int = 4
    iters: int = 30
    lr: float = 0.012
    w_quality: float = 1.0
    w_contact: float = 5.0
    w_reach: float = 200.0
    w_clear: float = 200.0
    w_trust: float = 0.5
    shift: float = 0.02
    turn: float = 0.3
    softness: float = 0.003
    rot_scale: float = 0.1
    approach_samples: int = 2
    max_points: int = 1024
    ik: IKCfg = field(default_factory=lambda: IKCfg(num_seeds=6, iters=50))

    def __post_init__(self):
        if self.num_grasps < 1 or self.iters < 0 or self.lr <= 0 or self.softness <= 0:
            raise ValueError("need num_grasps >= 1, iters >= 0, lr > 0 and softness > 0")
        if self.shift <= 0 or self.turn <= 0:
            raise ValueError("need shift > 0 and turn > 0")


class RefineResult(NamedTuple):
    """Refined grasps.

    Attributes:
        poses: ``[G, 4, 4]`` refined ``world <- hand`` poses.
        cost: ``[G]`` final cost; start_cost: ``[G]`` the cost before the first step.
        residual: ``[G]`` final IK residual of the grasp configuration (square root of the reach term's).
        seconds: wall time [s].
    """

    poses: Tensor
    cost: Tensor
    start_cost: Tensor
    residual: Tensor
    seconds: float


def _skew(w: Tensor) -> Tensor:
    z = torch.zeros_like(w[..., 0])
    return torch.stack([torch.stack([z, -w[..., 2], w[..., 1]], -1), torch.stack([w[..., 2], z, -w[..., 0]], -1),
                        torch.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def _moved(T0: Tensor, xi: Tensor) -> Tensor:
    """``T0 [G, 4, 4]`` moved by ``xi [G, 6]`` (hand-frame translation, rotation vector)."""
    top = torch.cat([T0[:, :3, :3] @ torch.linalg.matrix_exp(_skew(xi[:, 3:])),
                     (T0[:, :3, 3] + (T0[:, :3, :3] @ xi[:, :3, None])[..., 0])[..., None]], -1)
    return torch.cat([top, T0[:, 3:]], 1)


def _soft_box(loc: Tensor, lo: Tensor, hi: Tensor, tau: float) -> Tensor:
    """Soft indicator ``[..]`` of hand-local points ``loc [.., 3]`` inside the box ``lo [3] .. hi [3]``."""
    return (torch.sigmoid((loc - lo) / tau) * torch.sigmoid((hi - loc) / tau)).prod(-1)


def _hand_boxes(hand: HandCfg, dt, dev) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``(closing lo, hi [3], body lo, hi [3, 3])``: the closing region and the two fingers and the palm."""
    ha, hh, d, fw = hand.aperture / 2, hand.hand_height / 2, hand.hand_depth, hand.finger_width
    closing = torch.tensor([[0.0, -ha, -hh], [d, ha, hh]], dtype=dt, device=dev)
    body = torch.tensor([[[0.0, ha, -hh], [d, ha + fw, hh]], [[0.0, -ha - fw, -hh], [d, -ha, hh]],
                         [[-hand.palm_depth, -hand.palm_width / 2, -hand.palm_height / 2],
                          [0.0, hand.palm_width / 2, hand.palm_height / 2]]], dtype=dt, device=dev)
    return closing[0], closing[1], body[:, 0], body[:, 1]


def refine_grasps(poses: Tensor, part_points: Tensor, scene_points: Tensor, model: CollisionModel, q_start: Tensor,
                  hand: HandCfg, approach_distance: float, cfg: RefineCfg = RefineCfg()) -> RefineResult:
    """Refine ``poses [G, 4, 4]`` (``world <- hand``) on the part ``part_points [P, 3]`` (module docstring).

    Args:
        poses: the candidates (e.g. the best ones by score); the result has their dtype / device.
        part_points: ``[P, 3]`` the target part's points; scene_points: ``[N, 3]`` the whole cloud.
        model: the motion planner's collision model (its robot gives the kinematics).
        q_start: ``[6]`` start configuration (the IK's reference).
        hand: the hand; approach_distance: pre-grasp offset along the approach [m].
        cfg: settings.
    """
    t0 = time.perf_counter()
    robot = model.robot
    dt, dev = poses.dtype, poses.device
    G = poses.shape[0]
    T0 = poses.detach()
    part = part_points.detach().to(dtype=dt, device=dev).reshape(-1, 3)
    cloud = scene_points.detach().to(dtype=dt, device=dev).reshape(-1, 3)
    reach_r = hand.bounding_radius + 3 * cfg.shift

    def nearby(pts: Tensor) -> tuple[Tensor, Tensor]:
        """The points within reach of some grasp (at most ``max_points``, an even stride) and ``[G, n]`` which."""
        near = torch.cdist(T0[:, :3, 3], pts) < reach_r
        keep = torch.nonzero(near.any(0)).flatten()
        if keep.numel() > cfg.max_points:
            keep = keep[torch.linspace(0, keep.numel() - 1, cfg.max_points, device=dev).round().long()]
        return pts[keep], near[:, keep]

    cloud, near = nearby(cloud)
    part, near_part = nearby(part)
    c_lo, c_hi, b_lo, b_hi = _hand_boxes(hand, dt, dev)
    tau = cfg.softness

    def frames(T: Tensor) -> tuple[Tensor, Tensor]:
        F = to_gripper_frame(T, hand, "grasp_frame").to(robot.dtype)
        pre = F.clone()
        pre[:, :3, 3] = F[:, :3, 3] - approach_distance * F[:, :3, 2]
        return F, pre

    ikc = replace(cfg.ik, frame="grasp_frame")
    with torch.no_grad():
        F0, P0 = frames(T0)
        q0 = q_start.to(dtype=robot.dtype, device=robot.device).reshape(6)
        qp = solve_ik(robot, P0, ikc, q_ref=q0).best
        qg = solve_ik(robot, F0, ikc, seeds=qp[:, None]).best
    xi = torch.zeros(G, 6, dtype=robot.dtype, device=robot.device, requires_grad=True)
    qp, qg = qp.clone().requires_grad_(True), qg.clone().requires_grad_(True)
    lo, hi = robot.joint_limits

    def _residual(T: Tensor, goal: Tensor) -> Tensor:
        """Squared IK residual ``|dp|^2 + rot_scale^2 |R - R_goal|_F^2 / 2`` (smooth at zero, unlike the rotation
        vector's)."""
        return (T[:, :3, 3] - goal[:, :3, 3]).pow(2).sum(-1) + cfg.rot_scale ** 2 * 0.5 * (
            T[:, :3, :3] - goal[:, :3, :3]).pow(2).sum((-1, -2))
    s = torch.linspace(0.0, 1.0, cfg.approach_samples + 2, dtype=robot.dtype, device=robot.device)[1:-1]

    def cost(xi: Tensor, qp: Tensor, qg: Tensor) -> tuple[Tensor, Tensor]:
        T = _moved(T0.to(robot.dtype), xi)
        R, o = T[:, :3, :3], T[:, :3, 3]
        loc_p = torch.einsum("gji,gpj->gpi", R, part.to(R)[None] - o[:, None])   # [G, P, 3]
        n_in = (_soft_box(loc_p, c_lo.to(R), c_hi.to(R), tau) * near_part).sum(-1)
        loc_s = torch.einsum("gji,gnj->gni", R, cloud.to(R)[None] - o[:, None])  # [G, N, 3]
        body = _soft_box(loc_s[:, :, None], b_lo.to(R), b_hi.to(R), tau).sum(-1)  # [G, N]
        quality = -torch.log1p(n_in) + cfg.w_contact * (body * near).sum(-1)
        F, pre = frames(T)
        eg, ep = _residual(robot.frame_pose(qg, "grasp_frame"), F), _residual(robot.frame_pose(qp, "grasp_frame"), pre)
        lim = (torch.relu(torch.stack([qp, qg]) - hi) ** 2 + torch.relu(lo - torch.stack([qp, qg])) ** 2).sum((0, 2))
        reach = eg + ep + lim
        qs = torch.cat([qp[:, None], qp[:, None] + s[None, :, None] * (qg - qp)[:, None]], 1)   # [G, A + 1, 6]
        clear = model.collision_cost(qs).sum(-1)
        trust = xi[:, :3].pow(2).sum(-1) / cfg.shift ** 2 + xi[:, 3:].pow(2).sum(-1) / cfg.turn ** 2
        total = (cfg.w_quality * quality + cfg.w_reach * reach + cfg.w_clear * clear + cfg.w_trust * trust)
        return total, eg.sqrt()

    params = [xi, qp, qg]
    m = [torch.zeros_like(p) for p in params]
    v = [torch.zeros_like(p) for p in params]
    start = None
    for it in range(cfg.iters):
        total, _ = cost(xi, qp, qg)
        if start is None:
            start = total.detach()
        grads = torch.autograd.grad(total.sum(), params)
        with torch.no_grad():
            for p, g, mi, vi in zip(params, grads, m, v, strict=True):   # Adam
                mi.mul_(0.9).add_(g, alpha=0.1)
                vi.mul_(0.999).addcmul_(g, g, value=0.001)
                p.sub_(cfg.lr * (mi / (1 - 0.9 ** (it + 1))) / ((vi / (1 - 0.999 ** (it + 1))).sqrt() + 1e-8))
    with torch.no_grad():
        total, res = cost(xi, qp, qg)
        start = total if start is None else start
        T = _moved(T0.to(robot.dtype), xi).to(dt)
    return RefineResult(T, total.to(dt), start.to(dt), res.to(dt), time.perf_counter() - t0)
