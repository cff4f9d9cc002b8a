"""Reaching a grasp: IK of the pre-grasp, a joint trajectory to it, and the straight approach to the grasp.

The motion (paper Sec. III-E, with a torch optimiser instead of MoveIt's OMPL) is

    q_start (end of the scan) --transit--> q_pre (IK of the pre-grasp) --approach--> q_grasp

- pre-grasp: the grasp pose moved back by ``approach_distance`` along its approach axis (``grasp_frame`` z);
- approach: ``approach_steps`` poses on the straight Cartesian segment pre-grasp -> grasp, solved by IK from
  ``q_pre`` (continuity checked: no joint jumps more than ``max_joint_jump`` between neighbours);
- transit (:func:`plan_joint_path`): the straight joint-space line if it is valid; else trajectory optimisation
  over ``num_seeds`` seeds (straight lines to the best goal configurations plus smooth random bumps), cost =
  collision hinge (waypoints and midpoints) + squared finite-difference velocity and acceleration + joint-limit
  hinge, Adam; else a sampling planner (``PlanCfg.sampler``): OMPL's RRT-Connect (:mod:`bishtorch.plan.sampling`,
  the default) or the hand-written one (:mod:`bishtorch.plan.rrt`).

Planning budget (``PlanCfg.budget_s``, seconds per :func:`plan_grasp` call on the clock ``PlanCfg.budget_clock``:
wall-clock or this process's CPU time, :mod:`bishtorch.plan.budget`; ``None`` = none): the loop over the grasps,
the optimiser's iterations and the sampler's time all stop when it is spent, and the result is
:data:`BUDGET_EXHAUSTED` (unless a plan was found first).

Every returned trajectory has passed :func:`~bishtorch.plan.validate.validate_paths` (dense, every joint step at
most ``check_step``, collisions and limits); otherwise the result is a failure with its cause in ``status``.
Poses are in the robot base frame (the frame of the occupancy grid).
"""

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import torch
from torch import Tensor

from bishtorch.plan.budget import BudgetClock, Deadline, clock
from bishtorch.plan.collision import CollisionModel
from bishtorch.plan.ik import IKCfg, solve_ik
from bishtorch.plan.rrt import RRTCfg, rrt_connect
from bishtorch.plan.sampling import OMPLCfg, ompl_connect
from bishtorch.plan.validate import validate_paths

__all__ = ["PlanCfg", "PlanResult", "TrajOptCfg", "approach_poses", "optimize_trajectories", "plan_grasp",
           "plan_joint_path", "SUCCESS", "START_INVALID", "UNREACHABLE", "GOAL_IN_COLLISION", "APPROACH_BLOCKED",
           "NO_PATH", "BUDGET_EXHAUSTED"]

SUCCESS = "success"
START_INVALID = "start in collision or outside the joint limits"
UNREACHABLE = "unreachable"
GOAL_IN_COLLISION = "goal in collision"
APPROACH_BLOCKED = "approach blocked"
NO_PATH = "no collision-free trajectory"
BUDGET_EXHAUSTED = "planning budget exhausted"


@dataclass(frozen=True)
class TrajOptCfg:
    """Trajectory optimisation settings (radians).

    Attributes:
        waypoints: ``W`` waypoints including both ends.
        num_seeds: ``B`` trajectories optimised together.
        iters: Adam iterations (at most; stops early once a seed validates).
        lr: Adam learning rate [rad].
        noise: standard deviation of the seed bumps ``sin(pi t) * eps`` [rad]; one seed per goal has none.
        w_collision, w_velocity, w_acceleration, w_limits: cost weights.
        check_every: validate the collision-free seeds every this many iterations.
        seed: generator seed of the bumps.
    """

    waypoints: int = 20
    num_seeds: int = 6
    iters: int = 100
    lr: float = 0.05
    noise: float = 0.6
    w_collision: float = 1000.0
    w_velocity: float = 1.0
    w_acceleration: float = 1.0
    w_limits: float = 100.0
    check_every: int = 10
    seed: int = 0


@dataclass(frozen=True)
class PlanCfg:
    """Grasp-reaching settings.

    Attributes:
        ik: IK of the pre-grasp (``ik.frame`` is the frame placed on the grasp poses).
        trajopt: the optimiser.
        sampler: the sampling fallback after the optimiser: ``"ompl"`` (OMPL's RRT-Connect, :attr:`ompl`),
            ``"rrt"`` (the hand-written RRT-Connect, :attr:`rrt`) or ``None`` (none).
        ompl: OMPL settings.
        rrt: hand-written RRT-Connect settings; ``None`` also disables the fallback when ``sampler = "rrt"``.
        budget_s: budget of one :func:`plan_grasp` call [s] (module docstring); ``None`` = unlimited.
        budget_clock: the budget's clock: ``"wall"`` or ``"cpu"`` (this process's CPU time, unmoved by other jobs).
        approach_distance: pre-grasp offset behind the grasp along the approach axis [m].
        approach_steps: IK poses on the approach segment (plus the pre-grasp).
        max_joint_jump: largest joint change between neighbouring approach poses [rad].
        max_goals: IK solutions of the pre-grasp tried (closest to the start first).
        group: grasps planned together: their valid pre-grasp configurations are the goals of one transit search
            (straight lines first, in the grasps' order, then one optimisation and one sampler call for all), so
            that a hard first grasp does not spend a budget the next ones could use; 1 = one grasp at a time, the
            paper's order (the first plannable grasp is taken).
        check_step: dense validation resolution (max per-joint step) [rad].
    """

    ik: IKCfg = field(default_factory=IKCfg)
    trajopt: TrajOptCfg = field(default_factory=TrajOptCfg)
    sampler: Literal["ompl", "rrt"] | None = "ompl"
    ompl: OMPLCfg = field(default_factory=OMPLCfg)
    rrt: RRTCfg | None = field(default_factory=RRTCfg)
    budget_s: float | None = None
    budget_clock: BudgetClock = "wall"
    approach_distance: float = 0.10
    approach_steps: int = 10
    max_joint_jump: float = 0.2
    max_goals: int = 4
    group: int = 1
    check_step: float = math.radians(1.0)

    def __post_init__(self):
        if self.sampler not in ("ompl", "rrt", None):
            raise ValueError(f"sampler must be 'ompl', 'rrt' or None, not {self.sampler!r}")
        if self.budget_s is not None and not self.budget_s > 0:
            raise ValueError(f"budget_s must be positive or None, not {self.budget_s}")
        clock(self.budget_clock)                                   # a ValueError naming the value
        if not (isinstance(self.group, int) and self.group >= 1):
            raise ValueError(f"group must be an integer >= 1, not {self.group!r}")


@dataclass
class PlanResult:
    """A plan, or why there is none.

    Attributes:
        status: :data:`SUCCESS` or the failure cause (:data:`UNREACHABLE`, :data:`GOAL_IN_COLLISION`,
            :data:`APPROACH_BLOCKED`, :data:`NO_PATH`, :data:`START_INVALID`, :data:`BUDGET_EXHAUSTED`).
        q: ``[N, 6]`` waypoints start -> pre-grasp -> grasp (``None`` on failure); validated densely.
        approach_start: index of the pre-grasp waypoint in ``q`` (the approach follows it).
        method: ``straight``, ``trajopt``, ``ompl`` or ``rrt_connect`` for the transit (``""`` on failure).
        grasp_index: which of the given grasps was planned (``-1`` on failure).
        seconds: wall time per phase.
        num_tried: grasps whose planning began (the rest were skipped: budget spent, or a plan found).
    """

    status: str
    q: Tensor | None = None
    approach_start: int = -1
    method: str = ""
    grasp_index: int = -1
    seconds: dict = field(default_factory=dict)
    num_tried: int = 0

    @property
    def success(self) -> bool:
        return self.status == SUCCESS


def approach_poses(grasp: Tensor, distance: float, steps: int) -> Tensor:
    """``[G, 4, 4]`` grasp poses -> ``[G, steps + 1, 4, 4]``: pre-grasp (index 0) to grasp (last) on the
    straight segment along each pose's ``z`` axis, orientation fixed."""
    t = torch.linspace(1.0, 0.0, steps + 1, dtype=grasp.dtype, device=grasp.device)  # remaining distance fraction
    P = grasp[:, None].repeat(1, steps + 1, 1, 1)
    P[..., :3, 3] = grasp[:, None, :3, 3] - (distance * t)[None, :, None] * grasp[:, None, :3, 2]
    return P


def _trajectory_cost(model: CollisionModel, q: Tensor, cfg: TrajOptCfg) -> tuple[Tensor, Tensor]:
    """``q [B, W, 6]`` -> ``(total [B], collision [B])``; collision on the waypoints and the segment midpoints."""
    qm = torch.cat([q, 0.5 * (q[:, 1:] + q[:, :-1])], dim=1)
    col = model.collision_cost(qm).sum(1)
    vel = q[:, 1:] - q[:, :-1]
    acc = q[:, 2:] - 2 * q[:, 1:-1] + q[:, :-2]
    lo, hi = model.robot.joint_limits
    lim = (torch.relu(q - hi) ** 2 + torch.relu(lo - q) ** 2).sum((1, 2))
    smooth = cfg.w_velocity * vel.pow(2).sum((1, 2)) + cfg.w_acceleration * acc.pow(2).sum((1, 2))
    total = cfg.w_collision * col + smooth + cfg.w_limits * lim
    return total, col


def optimize_trajectories(model: CollisionModel, q_start: Tensor, q_goals: Tensor, cfg: TrajOptCfg = TrajOptCfg(),
                          check_step: float = math.radians(1.0), deadline: Deadline | None = None
                          ) -> tuple[Tensor | None, dict]:
    """Optimise ``B`` seeds from ``q_start [6]`` to the goals ``q_goals [G, 6]`` (seed ``b`` ends at goal
    ``b mod G``); return the valid trajectory of lowest cost, ``[W, 6]``, or ``None``; and some statistics
    (``budget_exhausted``: stopped at ``deadline`` before ``cfg.iters``)."""
    dt, dev = model.robot.dtype, model.robot.device
    q0 = q_start.to(dtype=dt, device=dev).reshape(6)
    goals = q_goals.to(dtype=dt, device=dev).reshape(-1, 6)
    B, W, G = cfg.num_seeds, cfg.waypoints, goals.shape[0]
    gb = goals[torch.arange(B, device=dev) % G]  # [B, 6]
    t = torch.linspace(0.0, 1.0, W, dtype=dt, device=dev)[None, :, None]
    gen = torch.Generator().manual_seed(cfg.seed)
    eps = cfg.noise * torch.randn(B, 1, 6, generator=gen, dtype=torch.float64).to(dtype=dt, device=dev)
    eps[:G] = 0.0  # one straight line per goal
    init = q0 + t * (gb[:, None] - q0) + torch.sin(math.pi * t) * eps  # [B, W, 6]
    x = init[:, 1:-1].clone().requires_grad_(True)
    adam = _Adam(x, cfg.lr)
    ends0, ends1 = q0.expand(B, 1, 6), gb[:, None]
    stats = {"iters": 0, "validated": 0, "budget_exhausted": False}
    best = None
    for it in range(cfg.iters + 1):
        if deadline is not None and deadline.passed():
            stats["budget_exhausted"] = True
            break
        q = torch.cat([ends0, x, ends1], dim=1)
        total, col = _trajectory_cost(model, q, cfg)
        if it % cfg.check_every == 0 or it == cfg.iters:
            cand = torch.nonzero(col.detach() == 0).flatten()
            if cand.numel():
                qd = q.detach()
                ok = validate_paths(model, [qd[b] for b in cand], check_step)
                stats["validated"] += int(cand.numel())
                if bool(ok.any()):
                    good = cand[ok]
                    best = qd[good[total.detach()[good].argmin()]].clone()
                    break
        if it == cfg.iters:
            break
        (grad,) = torch.autograd.grad(total.sum(), x)
        adam.step(grad)
        stats["iters"] = it + 1
    return best, stats


def plan_joint_path(model: CollisionModel, q_start: Tensor, q_goals: Tensor, cfg: PlanCfg = PlanCfg(),
                    deadline: Deadline | None = None) -> tuple[Tensor | None, str, dict]:
    """Transit ``q_start [6]`` -> one of ``q_goals [G, 6]`` (tried in order): straight line, else trajectory
    optimisation, else the sampler (``cfg.sampler``); the optimiser and the sampler stop at ``deadline``
    (``stats["budget_exhausted"]`` tells). Returns ``(waypoints [N, 6] or None,
    method, statistics)``."""
    dt, dev = model.robot.dtype, model.robot.device
    q0 = q_start.to(dtype=dt, device=dev).reshape(6)
    goals = q_goals.to(dtype=dt, device=dev).reshape(-1, 6)
    stats: dict = {}
    lines = [torch.stack([q0, g]) for g in goals]
    ok = validate_paths(model, lines, cfg.check_step)
    if bool(ok.any()):
        return lines[int(torch.nonzero(ok)[0, 0])], "straight", stats
    t0 = time.perf_counter()
    path, stats["trajopt"] = optimize_trajectories(model, q0, goals, cfg.trajopt, cfg.check_step, deadline)
    stats["trajopt_s"] = time.perf_counter() - t0
    if path is not None:
        return path, "trajopt", stats
    left = None if deadline is None else deadline.left()
    if left is not None and left <= 0:
        stats["budget_exhausted"] = True
        return None, "", stats
    if cfg.sampler == "ompl":
        t0 = time.perf_counter()
        path, stats["ompl"] = ompl_connect(model, q0, goals, cfg.ompl, time_limit=left,
                                           budget_clock=cfg.budget_clock)
        stats["ompl_s"] = time.perf_counter() - t0
        if path is not None:
            return path, "ompl", stats
        # timed out on the budget (not on its own limit)
        if left is not None and left < cfg.ompl.time_limit and stats["ompl"]["timed_out"]:
            stats["budget_exhausted"] = True
    elif cfg.sampler == "rrt" and cfg.rrt is not None:
        t0 = time.perf_counter()
        path = rrt_connect(model, q0, goals, cfg.rrt, deadline=deadline)
        stats["rrt_s"] = time.perf_counter() - t0
        if path is not None:
            return path, "rrt_connect", stats
        if deadline is not None and deadline.passed():
            stats["budget_exhausted"] = True
    return None, "", stats


def plan_grasp(model: CollisionModel, q_start: Tensor, grasps: Tensor, cfg: PlanCfg = PlanCfg()) -> PlanResult:
    """Reach the first plannable grasp of ``grasps`` (in the given order, e.g. decreasing score; paper Sec. III-E).

    With ``cfg.group > 1`` the grasps are taken ``group`` at a time: the first of a group with a straight transit,
    else the one the group's optimisation or sampler reaches first; the paper's one-at-a-time order is
    ``group = 1``.

    Args:
        model: collision model (robot + world, with the target object's voxels cleared).
        q_start: ``[6]`` current configuration (the end of the scan path).
        grasps: ``[G, 4, 4]`` (or ``[4, 4]``) poses of ``cfg.ik.frame`` (``grasp_frame``: ``z`` = approach), e.g.
            :func:`bishtorch.grasp.hand.to_gripper_frame` ``(poses, hand, "grasp_frame")``.
        cfg: settings.

    Returns:
        :class:`PlanResult`; on failure ``status`` is the cause for the last grasp tried (or, when no grasp got
        as far, the most advanced failure: unreachable < goal in collision < approach blocked < no path);
        :data:`BUDGET_EXHAUSTED` when ``cfg.budget_s`` ran out before a plan was found (grasps left untried, or
        the optimiser / sampler cut short).
    """
    robot = model.robot
    dt, dev = robot.dtype, robot.device
    q0 = q_start.to(dtype=dt, device=dev).reshape(6)
    grasps = grasps.to(dtype=dt, device=dev).reshape(-1, 4, 4)
    secs: dict = {}
    t0 = time.perf_counter()
    deadline = Deadline.after(cfg.budget_s, cfg.budget_clock)
    if bool(model.in_collision(q0[None])[0]) or not bool(robot.within_limits(q0[None], tol=1e-6)[0]):
        return PlanResult(START_INVALID, seconds={"check_start": time.perf_counter() - t0})
    G = grasps.shape[0]
    poses = approach_poses(grasps, cfg.approach_distance, cfg.approach_steps)  # [G, K, 4, 4]
    pre = solve_ik(robot, poses[:, 0], cfg.ik, q_ref=q0)
    secs["ik"] = time.perf_counter() - t0
    rank = [UNREACHABLE, GOAL_IN_COLLISION, APPROACH_BLOCKED, NO_PATH]
    worst = 0
    exhausted = False
    tried = 0
    order = [g for g in range(G) if bool(pre.reachable[g])]
    for c0 in range(0, len(order), cfg.group):
        approaches, owners = [], []              # per grasp of the group: its valid approaches [n, K, 6]
        for g in order[c0:c0 + cfg.group]:
            if deadline is not None and deadline.passed():
                exhausted = True
                break
            tried += 1
            t1 = time.perf_counter()
            qa, failed = _approaches(model, q0, pre.q[g][pre.converged[g]], poses[g], cfg)
            secs[f"approach_{g}"] = time.perf_counter() - t1
            worst = max(worst, failed)
            if qa is not None:
                approaches.append(qa)
                owners += [g] * qa.shape[0]
        if approaches:
            qa = torch.cat(approaches)                                  # [M, K, 6], grasps in the given order
            g_key = owners[0] if cfg.group == 1 else f"{owners[0]}-{owners[-1]}"
            t1 = time.perf_counter()
            path, method, stats = plan_joint_path(model, q0, qa[:, 0], cfg, deadline)
            secs[f"transit_{g_key}"] = time.perf_counter() - t1
            secs.update({f"{k}_{g_key}": v for k, v in stats.items()})
            if path is not None:
                i_goal = int(((qa[:, 0] - path[-1]).norm(dim=1)).argmin())
                q = torch.cat([path, qa[i_goal, 1:]])
                secs["total"] = time.perf_counter() - t0
                return PlanResult(SUCCESS, q.to(q_start.dtype), path.shape[0] - 1, method, owners[i_goal], secs,
                                  tried)
            worst = 3
            if stats.get("budget_exhausted"):
                exhausted = True
        if exhausted:
            break
    secs["total"] = time.perf_counter() - t0
    if exhausted:
        secs["budget_s"] = cfg.budget_s
    return PlanResult(BUDGET_EXHAUSTED if exhausted else rank[worst], seconds=secs, num_tried=tried)


def _approaches(model: CollisionModel, q0: Tensor, sols: Tensor, poses: Tensor, cfg: PlanCfg
                ) -> tuple[Tensor | None, int]:
    """The valid approaches of one grasp: ``([n, K, 6] or None, failure rank)`` from its converged pre-grasp IK
    solutions ``sols [S, 6]`` and its approach poses ``poses [K, 4, 4]`` (pre-grasp first); the rank is 1 when every
    pre-grasp solution collides, 0 when no continuous approach converges, 2 when every approach is blocked."""
    K = poses.shape[0]
    sols = sols[(sols - q0).norm(dim=1).argsort()]
    sols = _unique(sols)[:cfg.max_goals]
    free = ~model.in_collision(sols)
    if not bool(free.any()):
        return None, 1
    sols = sols[free]
    # approach: all later poses solved from each pre-grasp solution in one batch
    n = sols.shape[0]
    targets = poses[1:].repeat(n, 1, 1)  # [n*(K-1), 4, 4]
    seeds = sols.repeat_interleave(K - 1, 0)[:, None]  # [n*(K-1), 1, 6]
    app = solve_ik(model.robot, targets, cfg.ik, seeds=seeds)
    qa = torch.cat([sols[:, None], app.q[:, 0].reshape(n, K - 1, 6)], 1)  # [n, K, 6]
    conv = app.converged[:, 0].reshape(n, K - 1).all(1)
    cont = (qa[:, 1:] - qa[:, :-1]).abs().amax((1, 2)) <= cfg.max_joint_jump
    good = conv & cont
    if not bool(good.any()):  # the grasp itself (or a continuous approach to it) is out of reach
        return None, 0
    idx = torch.nonzero(good).flatten()
    ok = validate_paths(model, [qa[i] for i in idx], cfg.check_step)
    idx = idx[ok]
    if idx.numel() == 0:
        return None, 2
    return qa[idx], 0


class _Adam:
    """Plain Adam on one tensor (``torch.optim`` imports ``torch._dynamo`` on first use: seconds on a CPU)."""

    def __init__(self, x: Tensor, lr: float, betas=(0.9, 0.999), eps: float = 1e-8):
        self.x, self.lr, self.b1, self.b2, self.eps, self.t = x, lr, betas[0], betas[1], eps, 0
        self.m, self.v = torch.zeros_like(x), torch.zeros_like(x)

    @torch.no_grad()
    def step(self, grad: Tensor) -> None:
        self.t += 1
        self.m.mul_(self.b1).add_(grad, alpha=1 - self.b1)
        self.v.mul_(self.b2).addcmul_(grad, grad, value=1 - self.b2)
        m_hat = self.m / (1 - self.b1 ** self.t)
        v_hat = self.v / (1 - self.b2 ** self.t)
        self.x.sub_(self.lr * m_hat / (v_hat.sqrt() + self.eps))


def _unique(q: Tensor, tol: float = 1e-2) -> Tensor:
    """Rows of ``q [N, 6]`` farther than ``tol`` (max-norm) from every earlier kept row."""
    keep: list[int] = []
    for i in range(q.shape[0]):
        if all(float((q[i] - q[j]).abs().max()) > tol for j in keep):
            keep.append(i)
    return q[keep]
