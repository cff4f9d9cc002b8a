"""Batched damped-least-squares inverse kinematics: ``T`` target poses x ``S`` seeds in one tensor loop.

This generalises :meth:`bishtorch.robot.kinematics.Robot.inverse` (one start per goal) to many seeds per
target, with what grasp planning needs on top: the step is ``dq = J^T (J J^T + lambda^2 I)^-1 e`` (``e`` =
:func:`~bishtorch.robot.kinematics.pose_error`, position [m] and rotation vector [rad] in the base frame;
``lambda = min(damping, |e|)``),
clipped to ``max_step`` rad per joint, then clamped to the joint limits (so every iterate and every returned
solution is inside them); the Jacobian and the pose come from one FK pass
(:func:`~bishtorch.robot.kinematics.jacobian_and_pose`), and converged rows leave the batch (active-set
compaction), so the cost falls as seeds converge.

Seeds: row ``0`` is ``q_ref`` when given (e.g. the current configuration), the others uniform inside the
limits from a seeded ``torch.Generator``; or pass ``seeds`` explicitly.

Example:
    >>> import torch
    >>> from bishtorch.robot import Robot
    >>> robot = Robot.load(dtype=torch.float64)
    >>> goal = robot.frame_pose(torch.tensor([[0.1, 0.3, -1.9, 0.2, -1.0, 0.3]], dtype=torch.float64), "grasp_frame")
    >>> res = solve_ik(robot, goal, IKCfg(num_seeds=8))
    >>> res.q.shape, bool(res.reachable[0])
    (torch.Size([1, 8, 6]), True)
"""

from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.robot.kinematics import Robot, jacobian_and_pose, pose_error

__all__ = ["IKCfg", "IKResult", "solve_ik", "sample_configurations"]


@dataclass(frozen=True)
class IKCfg:
    """IK settings.

    Attributes:
        frame: robot frame placed on the targets (``grasp_frame``: centre of the closing region).
        num_seeds: ``S`` seeds per target (ignored when ``seeds`` are passed).
        iters: maximum DLS iterations.
        damping: largest Levenberg-Marquardt ``lambda``; the step uses ``min(damping, |e|)``.
        max_step: per-joint step clip [rad] (keeps far seeds from jumping across branches).
        tol_pos, tol_rot: convergence tolerances [m], [rad].
        patience: every ``patience`` iterations, rows whose error (``|dp| + |dr|``) fell by less than
            ``min_progress`` (relative) since the last check stop (stalled at a limit or a singularity).
        min_progress: see ``patience``.
        seed: generator seed of the random seeds.
    """

    frame: str = "grasp_frame"
    num_seeds: int = 16
    iters: int = 100
    damping: float = 0.05
    max_step: float = 0.4
    tol_pos: float = 1e-5
    tol_rot: float = 1e-4
    patience: int = 10
    min_progress: float = 0.02
    seed: int = 0

    def __post_init__(self):
        if self.num_seeds < 1 or self.iters < 0 or self.damping < 0 or self.max_step <= 0:
            raise ValueError("need num_seeds >= 1, iters >= 0, damping >= 0, max_step > 0")


class IKResult(NamedTuple):
    """IK output for ``T`` targets x ``S`` seeds.

    Attributes:
        q: ``[T, S, 6]`` final iterates [rad], all inside the joint limits.
        err_pos: ``[T, S]`` position error [m].
        err_rot: ``[T, S]`` rotation error [rad].
        converged: ``[T, S]`` bool, both errors under the tolerances.
        reachable: ``[T]`` bool, some seed converged.
        best: ``[T, 6]`` per target the converged solution closest to ``q_ref`` (or with the smallest error
            when no ``q_ref``); the smallest-error iterate where nothing converged.
        best_index: ``[T]`` int64 seed index of ``best``.
    """

    q: Tensor
    err_pos: Tensor
    err_rot: Tensor
    converged: Tensor
    reachable: Tensor
    best: Tensor
    best_index: Tensor


def sample_configurations(robot: Robot, n: int, seed: int = 0, dtype=None, device=None) -> Tensor:
    """``[n, 6]`` uniform joint configurations inside the limits (seeded, drawn on the CPU then moved)."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.joint_limits
    u = torch.rand(n, 6, generator=g, dtype=torch.float64)
    q = lo.double().cpu() + (hi - lo).double().cpu() * u
    return q.to(dtype=dtype or robot.dtype, device=device or robot.device)


def _errors(T: Tensor, target: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    e = pose_error(T, target)  # [B, 6]
    return e, e[:, :3].norm(dim=1), e[:, 3:].norm(dim=1)


def solve_ik(robot: Robot, targets: Tensor, cfg: IKCfg = IKCfg(), seeds: Tensor | None = None,
             q_ref: Tensor | None = None) -> IKResult:
    """Solve ``T`` targets from ``S`` seeds each.

    Args:
        robot: the arm; its device / dtype are used (inputs are moved there).
        targets: ``[T, 4, 4]`` (or ``[4, 4]``) goal poses of ``cfg.frame`` in the robot base frame.
        cfg: settings.
        seeds: ``[S, 6]`` (shared by all targets) or ``[T, S, 6]`` initial configurations; default
            ``cfg.num_seeds`` seeds as described in the module docstring.
        q_ref: ``[6]`` or ``[T, 6]`` reference configuration: seed ``0`` (when ``seeds`` is None) and the
            preferred solution (closest in joint space).

    Returns:
        :class:`IKResult`.
    """
    dt, dev = robot.dtype, robot.device
    targets = targets.to(dtype=dt, device=dev)
    if targets.dim() == 2:
        targets = targets[None]
    if targets.shape[-2:] != (4, 4):
        raise ValueError(f"targets must be [T, 4, 4], got {tuple(targets.shape)}")
    T = targets.shape[0]
    if q_ref is not None:
        q_ref = q_ref.to(dtype=dt, device=dev).expand(T, 6)
    if seeds is None:
        S = cfg.num_seeds
        rand = sample_configurations(robot, T * S, cfg.seed, dt, dev).reshape(T, S, 6)
        if q_ref is not None:
            rand[:, 0] = q_ref
        seeds = rand
    else:
        seeds = seeds.to(dtype=dt, device=dev)
        seeds = seeds.expand(T, *seeds.shape[-2:]) if seeds.dim() == 2 else seeds
        S = seeds.shape[1]
    if seeds.shape != (T, S, 6):
        raise ValueError(f"seeds must be [S, 6] or [T, S, 6], got {tuple(seeds.shape)}")
    lo, hi = robot.joint_limits
    q = torch.minimum(torch.maximum(seeds.reshape(T * S, 6), lo), hi).clone()
    goal = targets.repeat_interleave(S, 0)  # [T*S, 4, 4]
    eye = torch.eye(6, dtype=dt, device=dev)
    active = torch.arange(T * S, device=dev)
    last = torch.full((T * S,), float("inf"), dtype=dt, device=dev)  # error at the last progress check
    for it in range(cfg.iters):
        qa = q[active]
        J, Tq = jacobian_and_pose(robot, qa, cfg.frame)
        e, ep, er = _errors(Tq, goal[active])
        done = (ep < cfg.tol_pos) & (er < cfg.tol_rot)
        if cfg.patience > 0 and it % cfg.patience == 0:
            err = ep + er
            done |= err > (1.0 - cfg.min_progress) * last[active]  # stalled
            last[active] = err
        if bool(done.any()):  # compaction: converged and stalled rows leave the batch
            keep = ~done
            active, qa, J, e = active[keep], qa[keep], J[keep], e[keep]
            if active.numel() == 0:
                break
        # error-proportional damping (Sugihara 2011): lambda = min(damping, |e|), so the step turns into
        # Gauss-Newton near the solution and converges fast even close to a singularity
        lam2 = torch.clamp(e.pow(2).sum(-1), max=cfg.damping ** 2) + 1e-12
        JJt = J @ J.transpose(1, 2) + lam2[:, None, None] * eye
        dq = (J.transpose(1, 2) @ torch.linalg.solve(JJt, e.unsqueeze(-1))).squeeze(-1)  # [A, 6]
        dq = dq.clamp(-cfg.max_step, cfg.max_step)
        q[active] = torch.minimum(torch.maximum(qa + dq, lo), hi)
    _, ep, er = _errors(robot.frame_pose(q, cfg.frame), goal)
    conv = ((ep < cfg.tol_pos) & (er < cfg.tol_rot)).reshape(T, S)
    q, ep, er = q.reshape(T, S, 6), ep.reshape(T, S), er.reshape(T, S)
    if q_ref is not None:
        score = (q - q_ref[:, None]).norm(dim=-1)
    else:
        score = ep + er
    # converged rows first, then the score; among non-converged, the smallest error
    big = score.detach().abs().max() + 1.0 if score.numel() else torch.tensor(1.0)
    key = torch.where(conv, score, big + ep + er)
    idx = key.argmin(dim=1)
    best = q[torch.arange(T, device=dev), idx]
    return IKResult(q, ep, er, conv, conv.any(dim=1), best, idx)
