"""RRT-Connect in joint space (Kuffner & LaValle 2000), the sampling fallback of :mod:`bishtorch.plan.trajopt`.

Trees are numpy arrays; every edge is checked densely (:func:`~bishtorch.plan.validate.densify` at
``check_step``) with one batched swept check
(:meth:`~bishtorch.plan.collision.CollisionModel.segment_in_collision`), the
CONNECT step included (the whole segment to the other tree is checked at once and cut at its first invalid
point). The goal tree may hold several roots (alternative IK solutions). Samples come from a seeded numpy
generator, iterations are bounded; a found path is shortcut (random pairs of nodes joined when the straight
segment is valid) and validated once more as a whole.
"""

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from bishtorch.plan.budget import Deadline
from bishtorch.plan.collision import CollisionModel
from bishtorch.plan.validate import densify, path_valid

__all__ = ["RRTCfg", "rrt_connect"]


@dataclass(frozen=True)
class RRTCfg:
    """RRT-Connect settings (joint space, radians).

    Attributes:
        max_iters: sampling iterations (each: one EXTEND and one CONNECT).
        step: EXTEND step length (Euclidean in joint space).
        check_step: dense check resolution (max per-joint change between checked points).
        shortcut_iters: random shortcut attempts on the found path.
        seed: numpy generator seed.
    """

    max_iters: int = 1500
    step: float = 0.4
    check_step: float = math.radians(1.0)
    shortcut_iters: int = 40
    seed: int = 0


class _Tree:
    def __init__(self, roots: np.ndarray):
        self.q = [r for r in roots]
        self.parent = [-1] * len(roots)

    def nearest(self, q: np.ndarray) -> int:
        return int(np.argmin(((np.asarray(self.q) - q) ** 2).sum(-1)))

    def add(self, q: np.ndarray, parent: int) -> int:
        self.q.append(q)
        self.parent.append(parent)
        return len(self.q) - 1

    def branch(self, i: int) -> list[np.ndarray]:
        out = []
        while i >= 0:
            out.append(self.q[i])
            i = self.parent[i]
        return out  # node .. root


def _free_prefix(model: CollisionModel, a: np.ndarray, b: np.ndarray, check_step: float, dt, dev) -> float:
    """Fraction ``s in [0, 1]`` of the segment ``a -> b`` that is valid from ``a`` (1 = all of it), by the swept
    dense check of :func:`~bishtorch.plan.validate.validate_paths`."""
    seg = torch.tensor(np.stack([a, b]), dtype=dt, device=dev)
    dense = densify(seg, check_step)
    out = ~model.robot.within_limits(dense, tol=1e-6)
    bad = model.segment_in_collision(dense) | out[1:] | out[:-1]  # [M-1] segments
    if not bool(bad.any()):
        return 1.0
    first = int(torch.nonzero(bad)[0, 0])  # segments before it are valid: dense[0 .. first]
    return first / (dense.shape[0] - 1)


def _steer(model, tree: _Tree, target: np.ndarray, step: float, check_step: float, dt, dev,
           connect: bool) -> tuple[int, bool]:
    """EXTEND (one ``step``) or CONNECT (all the way, cut at the first collision) ``tree`` towards ``target``.

    Returns ``(index of the last node added or -1, reached target)``."""
    i = tree.nearest(target)
    a = tree.q[i]
    d = target - a
    dist = float(np.linalg.norm(d))
    if dist < 1e-9:
        return i, True
    reach = dist if connect else min(step, dist)
    b = a + d * (reach / dist)
    s = _free_prefix(model, a, b, check_step, dt, dev)
    if s <= 0.0:
        return -1, False
    # add nodes every `step` along the valid part (CONNECT adds intermediate nodes like repeated EXTENDs)
    n = max(1, math.ceil(s * reach / step))
    last = i
    for k in range(1, n + 1):
        last = tree.add(a + d * (s * reach * k / n / dist), last)
    return last, s >= 1.0 and reach >= dist - 1e-12


def _shortcut(model, path: list[np.ndarray], cfg: RRTCfg, rng, dt, dev) -> list[np.ndarray]:
    for _ in range(cfg.shortcut_iters):
        if len(path) < 3:
            break
        i, j = sorted(rng.choice(len(path), 2, replace=False))
        if j - i < 2:
            continue
        if _free_prefix(model, path[i], path[j], cfg.check_step, dt, dev) >= 1.0:
            path = path[:i + 1] + path[j:]
    return path


def rrt_connect(model: CollisionModel, q_start: Tensor, q_goals: Tensor, cfg: RRTCfg = RRTCfg(),
                deadline: Deadline | None = None) -> Tensor | None:
    """Plan a collision-free joint path.

    Args:
        model: collision model (its robot's limits bound the samples).
        q_start: ``[6]`` start configuration.
        q_goals: ``[G, 6]`` (or ``[6]``) goal configurations (any one will do).
        cfg: settings.
        deadline: stop sampling when it passes (:class:`~bishtorch.plan.budget.Deadline`; ``None``: only
            ``cfg.max_iters``).

    Returns:
        ``[N, 6]`` waypoints from ``q_start`` to one of the goals (dtype / device of ``q_start``), validated densely;
        ``None`` if nothing was found within ``cfg.max_iters`` (or by ``deadline``) or an endpoint is invalid.
    """
    dt, dev = model.robot.dtype, model.robot.device
    goals = q_goals.reshape(-1, 6)
    ends = torch.cat([q_start.reshape(1, 6), goals]).to(dtype=dt, device=dev)
    bad = model.in_collision(ends) | ~model.robot.within_limits(ends, tol=1e-6)
    if bool(bad[0]) or bool(bad[1:].all()):
        return None
    ends_np = ends.detach().cpu().double().numpy()
    rng = np.random.default_rng(cfg.seed)
    lo, hi = (t.detach().cpu().double().numpy() for t in model.robot.joint_limits)
    ta, tb = _Tree(ends_np[:1]), _Tree(ends_np[1:][~bad[1:].cpu().numpy()])
    a_is_start = True
    path = None
    for _ in range(cfg.max_iters):
        if deadline is not None and deadline.passed():
            break
        q_rand = lo + (hi - lo) * rng.random(6)
        i_new, _ = _steer(model, ta, q_rand, cfg.step, cfg.check_step, dt, dev, connect=False)
        if i_new >= 0:
            j, reached = _steer(model, tb, ta.q[i_new], cfg.step, cfg.check_step, dt, dev, connect=True)
            if reached and j >= 0:
                pa, pb = ta.branch(i_new), tb.branch(j)  # node..root each; pb[0] == pa[0] (same config)
                start_side, goal_side = (pa, pb) if a_is_start else (pb, pa)
                path = start_side[::-1] + goal_side[1:]
                break
        ta, tb, a_is_start = tb, ta, not a_is_start
    if path is None:
        return None
    path = _shortcut(model, path, cfg, rng, dt, dev)
    out = torch.tensor(np.stack(path), dtype=dt, device=dev)
    if not path_valid(model, out, cfg.check_step):  # never return an unchecked path
        return None
    return out.to(dtype=q_start.dtype, device=q_start.device)
