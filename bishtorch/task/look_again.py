"""Look again before giving up (beyond the paper): extra eye-in-hand views of the unknown space around the target.

When the task fails in a way more seeing could mend, :func:`look_again` chooses a camera pose within the arm's reach
that sees most of the unknown voxels around the target (:func:`choose_views`: the next-best-view score of
:mod:`bishtorch.perception.next_view` over look-at candidates, the best ``top_k`` solved by batched IK for
``camera_optical``, kept when converged, inside the limits and collision-free), moves there on a validated path
(:func:`~bishtorch.plan.trajopt.plan_joint_path` in the collision world of the scan, unknown space an obstacle),
captures a frame (``capture``: the simulated eye-in-hand scan in the trials), fuses all frames again, updates the
occupancy grid, segments the map and runs :func:`~bishtorch.task.grasping.grasp_task` again; up to
``LookAgainCfg.max_views`` times.

When to look again is decided from the pipeline's own view only (:func:`look_again_reason`, never the ground
truth): no cluster categorized as the category, no point labelled with the part, no grasp candidate on it, or no
reachable grasp while the same grasps plan in the optimistic world where unknown voxels are free (the grasps are
blocked only by unknown space; ``check_unknown``); in that case the views are scored on the unknown voxels that
optimistic plan's arm runs through (:func:`blocking_unknown`), elsewhere on those around the target. When no
candidate view is reachable the result's cause is
:data:`~bishtorch.task.grasping.NO_VIEW` (the cause before is kept in ``evaluation["look_again"]``), never an
exception.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor

from bishtorch.perception.next_view import NextViewCfg, unknown_targets, view_candidates, view_scores
from bishtorch.perception.occupancy import UNKNOWN, OccupancyGrid
from bishtorch.plan.budget import Deadline
from bishtorch.plan.collision import CollisionModel
from bishtorch.plan.ik import IKCfg, solve_ik
from bishtorch.plan.trajopt import plan_joint_path
from bishtorch.plan.validate import densify
from bishtorch.robot.kinematics import Robot
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import Frame, Scan, SceneError, SurfelMap
from bishtorch.task.flow import SceneResult
from bishtorch.task.grasping import NO_VIEW, NOT_OBSERVED, TaskResult, grasp_task
from bishtorch.task.settings import TaskCfg
from bishtorch.task.world import collision_world

__all__ = ["LookAgainCfg", "ViewChoice", "blocking_unknown", "choose_views", "look_again", "look_again_reason",
           "region_of_interest"]

TARGET_NOT_FOUND = "no cluster categorized as the category"
PART_NOT_FOUND = "no point labelled with the part"
NO_CANDIDATE = "no grasp candidate on the part"
BLOCKED = "grasps blocked"


@dataclass(frozen=True)
class LookAgainCfg:
    """Look-again settings.

    Attributes:
        max_views: extra views at most.
        views: the candidate poses and the next-best-view score.
        top_k: best-scored candidates solved by IK (the rest are not tried).
        min_score: a view must score at least this (weighted unknown voxels seen).
        ik: IK of the camera poses (``frame`` = ``camera_optical``).
        check_unknown: for a motion-planning failure, look again only when the grasps plan with unknown voxels
            free (module docstring).
        check_budget_s: planning budget of that optimistic test [s].
        target_blockers: when the optimistic test plans, the views are scored on the unknown voxels its
            trajectory runs through (:func:`blocking_unknown`), not on those around the target: the space that
            blocks the grasp may lie along the arm, outside the target's box.
    """

    max_views: int = 2
    views: NextViewCfg = field(default_factory=NextViewCfg)
    top_k: int = 8
    min_score: float = 5.0
    ik: IKCfg = field(default_factory=lambda: IKCfg(frame="camera_optical", num_seeds=6, iters=40))
    check_unknown: bool = True
    check_budget_s: float = 3.0
    target_blockers: bool = True

    def __post_init__(self):
        if self.max_views < 0 or self.top_k < 1 or self.check_budget_s <= 0:
            raise ValueError("need max_views >= 0, top_k >= 1 and check_budget_s > 0")


@dataclass
class ViewChoice:
    """Reachable look-again views, best first.

    Attributes:
        q: ``[V, 6]`` joint configurations (converged IK, inside the limits, collision-free).
        poses: ``[V, 4, 4]`` their camera poses (FK); scores: ``[V]``.
        candidates: candidate poses scored; targets: unknown voxels scored.
        best_score: the best score of any candidate (reachable or not).
        seconds: wall time of the choice [s].
    """

    q: Tensor
    poses: Tensor
    scores: Tensor
    candidates: int
    targets: int
    best_score: float
    seconds: float


def region_of_interest(stages: SceneResult, res: TaskResult, margin: float) -> tuple[Tensor, Tensor] | None:
    """``(lo [3], hi [3])``: the bounding box of the target cluster's points (or, without a target, of every
    cluster's), grown by ``margin``; ``None`` without any cluster."""
    seg = stages.segmentation
    if seg is None or not seg.clusters:
        return None
    if 0 <= res.target_cluster < len(seg.clusters):          # an index into the segmentation's clusters
        pts = seg.clusters[res.target_cluster].cloud.points
    else:
        pts = torch.cat([c.cloud.points for c in seg.clusters])
    return pts.amin(0) - margin, pts.amax(0) + margin


def choose_views(grid: OccupancyGrid, model: CollisionModel, q_start: Tensor, lo: Tensor, hi: Tensor,
                 cam: CameraCfg, cfg: LookAgainCfg = LookAgainCfg(), z_min: float | None = None,
                 targets: Tensor | None = None) -> ViewChoice:
    """Score the candidate views of the box ``lo .. hi`` and keep the reachable ones of the best ``top_k``, best
    first (module docstring). ``q_start [6]``: the IK's reference (the current configuration). ``targets [U, 3]``:
    the unknown voxels to see (default: those of the box, :func:`~bishtorch.perception.next_view.unknown_targets`)."""
    t0 = time.perf_counter()
    robot: Robot = model.robot
    if targets is None:
        targets = unknown_targets(grid, lo, hi, z_min, cfg.views.max_targets)
    centre = ((lo + hi) / 2).to(grid.dtype)
    poses = view_candidates(centre.to(grid.device), cfg.views)
    scores = view_scores(grid, poses, targets.to(poses), cam, cfg.views)
    order = scores.argsort(descending=True)[:cfg.top_k]
    order = order[scores[order] >= cfg.min_score]
    best = float(scores.max()) if scores.numel() else 0.0
    empty = ViewChoice(q_start.new_zeros(0, 6), poses.new_zeros(0, 4, 4), scores.new_zeros(0), len(poses),
                       len(targets), best, 0.0)
    if order.numel() == 0:
        empty.seconds = time.perf_counter() - t0
        return empty
    ik = solve_ik(robot, poses[order], replace(cfg.ik, frame="camera_optical"), q_ref=q_start)
    q = ik.best                                                                   # [K, 6]
    ok = ik.reachable & robot.within_limits(q, tol=1e-6) & ~model.in_collision(q)
    q, sc = q[ok], scores[order][ok]
    out = ViewChoice(q, robot.frame_pose(q, "camera_optical") if q.shape[0] else empty.poses, sc, len(poses),
                     len(targets), best, 0.0)
    out.seconds = time.perf_counter() - t0
    return out


def blocking_unknown(grid: OccupancyGrid, model: CollisionModel, trajectory: Tensor, max_targets: int,
                     step: float) -> Tensor:
    """``[B, 3]`` centres of the UNKNOWN voxels that the robot's collision spheres overlap along ``trajectory
    [N, 6]`` (densified to ``step`` rad): the unknown space that blocks a plan found with unknown space free; at
    most ``max_targets`` (an even stride); the grid's dtype / device."""
    q = densify(trajectory.to(dtype=model.robot.dtype, device=model.robot.device), step)
    c = model.sphere_centers(q).transpose(0, 1).reshape(-1, 3).to(grid.dtype)     # [K*N, 3], sphere by sphere
    r = (model.radii + model.voxel_radius).to(grid.dtype).repeat_interleave(q.shape[0])   # [K*N]
    unk = grid.centers()[grid.states() == UNKNOWN]                                  # [U, 3]
    hit = torch.zeros(unk.shape[0], dtype=torch.bool, device=unk.device)
    for i in range(0, c.shape[0], 256):      # a chunk is a few spheres' sweeps: only the voxels in its box
        ci, ri = c[i:i + 256].to(unk.device), r[i:i + 256].to(unk.device)
        box = ((unk >= ci.amin(0) - ri.max()) & (unk <= ci.amax(0) + ri.max())).all(1)
        idx = torch.nonzero(box & ~hit).flatten()
        if idx.numel():
            hit[idx] |= (torch.cdist(unk[idx], ci) <= ri).any(1)
    pts = unk[hit]
    if pts.shape[0] > max_targets:
        pts = pts[torch.linspace(0, pts.shape[0] - 1, max_targets, device=pts.device).round().long()]
    return pts


def look_again_reason(res: TaskResult) -> str:
    """Why more seeing could help, from the pipeline's own view (``""``: it would not, or the task planned)."""
    if res.planned:
        return ""
    if res.target_cluster < 0:
        return TARGET_NOT_FOUND
    if res.evaluation.get("part_points", 0) == 0:
        return PART_NOT_FOUND
    if res.num_candidates == 0:
        return NO_CANDIDATE
    return BLOCKED if res.plan_status else ""


def _cat_scans(a: Scan, b: Scan) -> Scan:
    f = Frame(*(torch.cat([getattr(a.frames, k), getattr(b.frames, k)]) for k in
                ("depth", "object_id", "part_label", "normal", "pose")))
    return Scan(f, torch.cat([a.q, b.q.to(a.q)]), torch.cat([a.times, b.times.to(a.times) + a.times[-1]]), a.seed,
                a.noisy)


def _copy_grid(grid: OccupancyGrid) -> OccupancyGrid:
    g = OccupancyGrid(grid.cfg, grid.dtype, grid.device)
    g.logodds.copy_(grid.logodds)
    g.observed.copy_(grid.observed)
    return g


def look_again(res: TaskResult, stages: SceneResult, scan: Scan, grid: OccupancyGrid, robot: Robot, category: str,
               part: int | str, cfg: TaskCfg, la: LookAgainCfg, *, cam: CameraCfg, capture: Callable[[Tensor], Scan],
               fuse: Callable[[Scan], SurfelMap], segment: Callable[[SurfelMap, Tensor], SceneResult],
               q_moves: Tensor, object_categories: dict[int, str] | None = None) -> TaskResult:
    """Look again while it could help (module docstring), starting from the task result ``res`` on ``stages``.

    Args:
        res: the first attempt (``grasp_task`` with ``plan_unobserved=True`` when there is ground truth).
        stages: its segmented scene; scan: its frames; grid: its occupancy grid (not modified).
        robot, category, part, cfg: as for :func:`~bishtorch.task.grasping.grasp_task`.
        la: look-again settings.
        cam: the camera.
        capture: joint configuration ``[6]`` -> one-frame :class:`~bishtorch.sensor.frames.Scan` taken there.
        fuse: frames -> fused map (may raise :class:`~bishtorch.sensor.frames.SceneError`).
        segment: ``(fused map, camera poses [F, 4, 4])`` -> segmented scene (error policy ``"record"``).
        q_moves: ``[M, 6]`` joint states the arm went through so far (scan path); the last is the current one.
        object_categories: ground truth for scoring only.

    Returns:
        The last task result; ``evaluation["look_again"]`` lists the views (score, timing) and why it stopped,
        ``seconds["look_again"]`` the time of everything after the first attempt.
    """
    t_all = time.perf_counter()
    q_moves = torch.as_tensor(q_moves).reshape(-1, 6)
    log: dict = {"views": [], "stopped": "", "cause_before": res.cause, "reason_first": look_again_reason(res)}
    for _ in range(la.max_views):
        why = look_again_reason(res)
        if not why:
            log["stopped"] = "planned" if res.planned else "nothing more to see"
            break
        rec: dict = {"reason": why}
        if why == BLOCKED and la.check_unknown:
            t = time.perf_counter()
            opt = replace(cfg, unknown_free=True, refine=None, plan=replace(cfg.plan, budget_s=la.check_budget_s))
            probe = grasp_task(stages, grid, robot, category, part, opt, q_scan=q_moves)
            rec["check_unknown_s"] = time.perf_counter() - t
            if not probe.planned:
                log["stopped"] = "the grasps are blocked by more than unknown space"
                log["views"].append(rec)
                break
        t = time.perf_counter()
        plane = stages.segmentation.plane if stages.segmentation is not None else None
        world = collision_world(grid, robot, None, q_moves, cfg, plane, stages.surfels.points)
        targets = None
        if why == BLOCKED and la.check_unknown and la.target_blockers and probe.trajectory is not None:
            targets = blocking_unknown(grid, world, probe.trajectory, la.views.max_targets, cfg.plan.check_step)
            rec["blockers"] = int(targets.shape[0])
            targets = targets if targets.shape[0] else None
        roi = region_of_interest(stages, res, la.views.margin)
        if roi is None:
            c = grid.centers().reshape(-1, 3)
            roi = (c.amin(0), c.amax(0))
        z_min = None
        if plane is not None:
            pl = plane.double()
            centre = (roi[0] + roi[1]).double() / 2
            z_min = float(-(pl[3] + pl[0] * centre[0] + pl[1] * centre[1]) / pl[2]) + grid.cfg.resolution / 2
        if targets is not None:                  # look at the blockers: their box, grown by the margin
            roi = (targets.amin(0) - la.views.margin, targets.amax(0) + la.views.margin)
        choice = choose_views(grid, world, q_moves[-1], roi[0], roi[1], cam, la, z_min, targets)
        rec.update({"choose_s": choice.seconds, "candidates": choice.candidates, "targets": choice.targets,
                    "best_score": choice.best_score, "reachable": int(choice.q.shape[0])})
        path = None
        for k in range(choice.q.shape[0]):
            path, _, _ = plan_joint_path(world, q_moves[-1], choice.q[k:k + 1], cfg.plan,
                                         Deadline.after(cfg.plan.budget_s, cfg.plan.budget_clock))
            if path is not None:
                rec["score"] = float(choice.scores[k])
                break
        rec["move_s"] = time.perf_counter() - t - choice.seconds
        if path is None:
            log["views"].append(rec)
            log["stopped"] = NO_VIEW
            res.cause, res.success = NO_VIEW, (False if res.success is not None else None)
            res.message = (f"{NO_VIEW} ({choice.targets} unknown voxels around the target, best score "
                           f"{choice.best_score:.1f}, {choice.q.shape[0]} reachable of the best {la.top_k}); "
                           f"before: {res.message}")
            break
        t = time.perf_counter()
        new = capture(path[-1].detach().cpu())
        scan = _cat_scans(scan, new)
        q_moves = torch.cat([q_moves, path[1:].detach().to(q_moves)])
        grid = _copy_grid(grid).integrate(new.frames.depth, new.poses, cam)
        rec["scan_s"] = time.perf_counter() - t
        t = time.perf_counter()
        try:
            stages = segment(fuse(scan), scan.poses)
        except SceneError as e:
            rec["error"] = str(e)
            log["views"].append(rec)
            log["stopped"] = "fusion failed"
            res.cause, res.message = NOT_OBSERVED, f"fusion failed after a look-again view: {e}"
            break
        rec["segment_s"] = time.perf_counter() - t
        res = grasp_task(stages, grid, robot, category, part, cfg, q_scan=q_moves, object_categories=object_categories,
                         plan_unobserved=True)
        rec["cause"] = res.cause
        log["views"].append(rec)
    else:
        log["stopped"] = log["stopped"] or ("planned" if res.planned else "view limit")
    res.evaluation["look_again"] = log
    res.seconds["look_again"] = time.perf_counter() - t_all
    res.evaluation["frames"] = len(scan)
    return res
