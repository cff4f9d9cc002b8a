"""OMPL's RRT-Connect in joint space, the sampling fallback of :mod:`bishtorch.plan.trajopt` (MoveIt's default
planner, paper Sec. III-E).

OMPL (``ompl`` 2.x nanobind bindings, imported lazily) searches a 6-D ``RealVectorStateSpace`` bounded by the
joint limits. Collisions are ours:

- states: :meth:`~bishtorch.plan.collision.CollisionModel.in_collision` plus the limits (a Python ``bool``; the
  bindings raise ``std::bad_cast`` on a numpy bool);
- motions: a :class:`ompl.base.MotionValidator` subclass runs the swept dense check of
  :func:`~bishtorch.plan.validate.validate_paths` on each edge (every joint step at most ``check_step``), so the
  tree never holds an edge our validator would reject and OMPL's own discrete resolution plays no part.

The goal is an :class:`ompl.base.GoalStates` holding the valid alternative IK solutions. An approximate solution
counts as none (``haveExactSolutionPath``). The path is simplified (``SimpleSetup.simplifySolution``) and then
validated once more as a whole by :func:`~bishtorch.plan.validate.path_valid`; a path that fails is not returned.

Seeding: OMPL draws every generator's seed from one process-wide sequence, which can be seeded only before the
first random number of the process (``ompl.util.RNG.setSeed``). :func:`ompl_connect` seeds it with
``OMPLCfg.seed`` on its first call in a process; the same sequence of calls in a fresh process then gives the
same paths, but two equal calls in one process do not.
"""

import math
import time
from dataclasses import dataclass

import torch
from torch import Tensor

from bishtorch.plan.budget import BudgetClock, Deadline
from bishtorch.plan.collision import CollisionModel
from bishtorch.plan.validate import densify, path_valid

__all__ = ["OMPLCfg", "ompl_connect", "seed_ompl"]

_SEEDED: list[int] = []  # the seed given to OMPL in this process (at most one)


@dataclass(frozen=True)
class OMPLCfg:
    """OMPL RRT-Connect settings (joint space, radians).

    Attributes:
        time_limit: planning time per call [s] (the plan budget may cut it shorter).
        range: RRT-Connect's extension length (``setRange``); ``0`` = OMPL's default (a fifth of the space's
            maximum extent).
        simplify: simplify the found path (``PathSimplifier.simplify``, stopped at ``simplify_time``; not
            ``SimpleSetup.simplifySolution``, whose first full pass ignores the time: seconds with our checks).
        simplify_time: time limit of the simplification [s] (the plan budget may cut it shorter).
        check_step: dense check resolution of every edge (max per-joint change between checked points).
        seed: OMPL's process-wide seed, applied at the first call in a process (module docstring); ``None``
            leaves OMPL's random seed.
    """

    time_limit: float = 2.0
    range: float = 0.0
    simplify: bool = True
    simplify_time: float = 0.25
    check_step: float = math.radians(1.0)
    seed: int | None = 0


def _import_ompl():
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_ERROR)
    return ob, og, ou


def seed_ompl(seed: int) -> bool:
    """Seed OMPL's process-wide generator; ``False`` if it was seeded (or used) already in this process."""
    _, _, ou = _import_ompl()
    if _SEEDED:
        return _SEEDED[0] == seed
    _SEEDED.append(seed)
    ou.RNG.setSeed(int(seed))
    return True


def _motion_validator(ob, si, model: CollisionModel, check_step: float, counts: dict):
    dt, dev = model.robot.dtype, model.robot.device

    class SweptMotionValidator(ob.MotionValidator):
        """Edge ``s1 -> s2`` valid when its dense swept check passes (the limits at every dense point)."""

        def checkMotion(self, s1, s2, *last_valid) -> bool:  # noqa: N802 (OMPL's name)
            counts["motions"] += 1
            seg = torch.tensor([list(s1[0:6]), list(s2[0:6])], dtype=dt, device=dev)
            dense = densify(seg, check_step)
            if not bool(model.robot.within_limits(dense, tol=1e-6).all()):
                return False
            return not bool(model.segment_in_collision(dense).any())

    return SweptMotionValidator(si)


def ompl_connect(model: CollisionModel, q_start: Tensor, q_goals: Tensor, cfg: OMPLCfg = OMPLCfg(),
                 time_limit: float | None = None, budget_clock: BudgetClock = "wall") -> tuple[Tensor | None, dict]:
    """Plan a collision-free joint path with OMPL's RRT-Connect.

    Args:
        model: collision model (its robot's limits bound the state space).
        q_start: ``[6]`` start configuration.
        q_goals: ``[G, 6]`` (or ``[6]``) goal configurations (any one will do; the invalid ones are dropped).
        cfg: settings.
        time_limit: planning time [s] overriding ``cfg.time_limit`` when smaller (the remaining plan budget).
        budget_clock: the clock of both limits (:mod:`bishtorch.plan.budget`): ``"wall"`` (OMPL's own timer) or
            ``"cpu"`` (this process's CPU time, through a termination condition OMPL polls).

    Returns:
        ``(path, stats)``: ``[N, 6]`` waypoints from ``q_start`` to one of the goals (dtype / device of
        ``q_start``), validated densely, or ``None`` (endpoints invalid, no exact solution within the time, or the
        simplified path failed the dense check); ``stats``: ``status`` (OMPL's planner status), ``motions``
        checked, ``solve_s``, ``simplify_s``, ``timed_out``.
    """
    stats: dict = {"status": "", "motions": 0, "solve_s": 0.0, "simplify_s": 0.0, "timed_out": False}
    dt, dev = model.robot.dtype, model.robot.device
    goals = q_goals.reshape(-1, 6)
    ends = torch.cat([q_start.reshape(1, 6), goals]).to(dtype=dt, device=dev)
    bad = model.in_collision(ends) | ~model.robot.within_limits(ends, tol=1e-6)
    if bool(bad[0]) or bool(bad[1:].all()):
        stats["status"] = "invalid start" if bool(bad[0]) else "invalid goals"
        return None, stats
    limit = cfg.time_limit if time_limit is None else min(cfg.time_limit, time_limit)
    if limit <= 0:
        stats["status"], stats["timed_out"] = "no time", True
        return None, stats
    ob, og, _ = _import_ompl()
    if cfg.seed is not None and not _SEEDED:
        seed_ompl(cfg.seed)
    lo, hi = (t.detach().cpu().double().tolist() for t in model.robot.joint_limits)
    space = ob.RealVectorStateSpace(6)
    bounds = ob.RealVectorBounds(6)
    for j in range(6):
        bounds.setLow(j, lo[j])
        bounds.setHigh(j, hi[j])
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()

    def state_valid(s) -> bool:
        q = torch.tensor([list(s[0:6])], dtype=dt, device=dev)
        return bool(model.robot.within_limits(q, tol=1e-6)[0]) and not bool(model.in_collision(q)[0])

    ss.setStateValidityChecker(state_valid)
    validator = _motion_validator(ob, si, model, cfg.check_step, stats)
    si.setMotionValidator(validator)
    ends_list = ends.detach().cpu().double().tolist()
    start = space.allocState()
    start[0:6] = ends_list[0]
    ss.setStartState(start)
    goal = ob.GoalStates(si)
    for k, q in enumerate(ends_list[1:]):
        if not bool(bad[1 + k]):
            g = space.allocState()
            g[0:6] = q
            goal.addState(g)
    ss.setGoal(goal)
    planner = og.RRTConnect(si)
    if cfg.range > 0:
        planner.setRange(cfg.range)
    ss.setPlanner(planner)
    t0 = time.perf_counter()
    if budget_clock == "wall":
        status = ss.solve(float(limit))
    else:
        end = Deadline.after(float(limit), budget_clock)
        status = ss.solve(ob.PlannerTerminationCondition(end.passed))   # polled by the planner, GIL held
    stats["solve_s"] = time.perf_counter() - t0
    stats["status"] = str(status)
    if not ss.haveExactSolutionPath():  # bool(status) is also true for an approximate solution
        used = stats["solve_s"] if budget_clock == "wall" else float(limit) - end.left()
        stats["timed_out"] = used >= limit * 0.95
        return None, stats
    p = ss.getSolutionPath()
    if cfg.simplify:  # OMPL's simplifier (vertex reduction, shortcuts, B-spline smoothing), cut off at the time
        t0 = time.perf_counter()
        t_simp = cfg.simplify_time if time_limit is None else min(cfg.simplify_time, time_limit - stats["solve_s"])
        if t_simp > 0:
            ss.getPathSimplifier().simplify(p, float(t_simp), False)
        stats["simplify_s"] = time.perf_counter() - t0
    out = torch.tensor([list(p.getState(i)[0:6]) for i in range(p.getStateCount())], dtype=dt, device=dev)
    out[0] = ends[0]  # the start as given (float64 round trip of a float32 start is exact; this guards others)
    if not path_valid(model, out, cfg.check_step):  # never return a path our own checker rejects
        stats["status"] = "rejected by the dense check"
        return None, stats
    return out.to(dtype=q_start.dtype, device=q_start.device), stats
