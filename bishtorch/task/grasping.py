"""The part-based grasping task (paper Sec. III-E and IV-B): "grasp the object of category ``c*`` by part ``l*``".

:func:`grasp_task` takes the output of the scene pipeline (:mod:`bishtorch.task.flow`: fused map, table
plane + clusters, BiSH-PA per cluster), the occupancy grid of the scan, the robot and the request, and

1. chooses the **target cluster**: among the clusters categorized as ``category``, the most confident one (rule
   below); its points labelled ``part`` are the target part;
2. plans grasps on that part against the **whole scene cloud** (:func:`bishtorch.grasp.plan_grasps`: GPD-style
   candidates on the part, collision-checked against every surfel, ranked by the analytic score);
3. converts them to the robot's ``grasp_frame`` (:func:`bishtorch.grasp.to_gripper_frame`) and tries at most
   ``TaskCfg.max_grasps`` of them in decreasing score order with IK + motion planning
   (:func:`bishtorch.plan.plan_grasp`) from the last scan configuration, each as it is and turned half a turn
   about its approach axis (the parallel gripper is symmetric under that turn, which moves the wrist camera to
   the other side); the first feasible one is chosen.

Collision world (:func:`collision_world`): the fitted table plane, tested exactly against the links' cells, stands
for the table layer of the grid; the occupancy grid's other occupied **and unknown** voxels are obstacles
(the paper's MoveIt setup), minus the voxels closer than ``2 R_octree`` to a point of the target object (so the
grasp is not a collision with the object itself) and minus the volume the robot itself swept along the scan path
(its collision spheres at the scan configurations and between them, padded so that the scan configurations
validate; a MoveIt-style self filter: the arm occupied that space while scanning, so nothing else can be
there). Without the second clearing the start configuration lies in the unknown space around the camera's own
body and no plan can start.

Most confident cluster (when several are categorized as ``category``): the smallest **score ratio**
``s_c* / s_2``, ``s_c*`` = the cluster's categorization score of ``category`` (the minimum: BiSH-PA scores are
distances, smaller is better) and ``s_2`` = its second-smallest score, i.e. the widest relative margin to the
runner-up; ties: the larger cluster, then the lower index. A ratio is used rather than the raw score because
the scores grow with the silhouettes' size and the number of views used.

Failure causes (:data:`CAUSES`; paper Fig. 12; the first cause in pipeline order is reported, as the paper
stops a trial at its first failure):

- ``not observed``: no cluster at all (or none of the object: ground truth), or the object's cluster has too few
  points for BiSH-PA;
- ``classification``: no cluster categorized as ``category`` while (ground truth) the object has one; or the
  chosen cluster's ground-truth object is not of ``category``;
- ``segmentation``: no point of the target cluster labelled ``part``; or (ground truth) the chosen grasp's
  closing region holds no ground-truth point of ``part`` on an object of ``category``;
- ``grasp planning``: no grasp candidate on the part;
- ``motion planning``: no collision-free reachable trajectory for any of the candidates tried (with
  ``TaskCfg.refine``, nor for the refined best ones, :mod:`bishtorch.task.refine`; ``plan_status`` says why, e.g.
  the planning budget ran out);
- ``no reachable look-again view`` (:mod:`bishtorch.task.look_again` only): more views were needed, and no
  candidate view could be reached.

Ground truth (the fused map's per-point object ids and part labels, the clusters' majority ids, and the scene's
object categories) is used **only** for scoring (:func:`evaluate_grasp`, the cause attribution above), never
for planning. Success (paper): the gripper's closing region at the chosen grasp holds ground-truth points of the
requested part on an object of the requested category.

Every bad input ends in a :class:`TaskResult` with its cause and a message, never an exception (except for a
``category`` / ``part`` that does not exist at all: :class:`TaskError`).
"""

import math
import time
from dataclasses import dataclass, field

import torch
from torch import Tensor

from bishtorch.data.procedural import CATEGORIES
from bishtorch.grasp import GraspError, HandCfg, plan_grasps, to_gripper_frame
from bishtorch.grasp.quality import AnalyticScorer, closing_region
from bishtorch.perception.occupancy import OccupancyCfg, OccupancyGrid, build_occupancy
from bishtorch.pipeline.segmenter import MIN_POINTS
from bishtorch.plan.trajopt import plan_grasp
from bishtorch.robot.kinematics import Robot
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import SurfelMap
from bishtorch.task.flow import ClusterResult, SceneResult
from bishtorch.task.refine import refine_grasps
from bishtorch.task.settings import TaskCfg
from bishtorch.task.world import collision_world

__all__ = ["TaskError", "TaskCfg", "TaskResult", "CAUSES", "NOT_OBSERVED", "CLASSIFICATION", "SEGMENTATION",
           "GRASP_PLANNING", "MOTION_PLANNING", "NO_VIEW", "PHASES", "choose_target", "evaluate_grasp", "grasp_task",
           "grasp_scene", "part_index"]

NOT_OBSERVED = "not observed"
CLASSIFICATION = "classification"
SEGMENTATION = "segmentation"
GRASP_PLANNING = "grasp planning"
MOTION_PLANNING = "motion planning"
NO_VIEW = "no reachable look-again view"
CAUSES = (NOT_OBSERVED, CLASSIFICATION, SEGMENTATION, GRASP_PLANNING, MOTION_PLANNING, NO_VIEW)
# Table IV's phases (keys of TaskResult.seconds), in order.
PHASES = ("cluster_extraction", "filter", "classification_segmentation", "grasp_planning", "motion_planning")


class TaskError(ValueError):
    """The request itself is invalid (unknown category or part name)."""


@dataclass
class TaskResult:
    """Outcome of one grasping task.

    Attributes:
        category, part: the request (part as its label index and name).
        planned: the pipeline found a grasp and a trajectory (its own view, no ground truth).
        success: ``planned`` and the ground-truth check passed (``None`` when there is no ground truth).
        cause: the first failure cause (one of :data:`CAUSES`), ``None`` on success (or when ``planned`` and no
            ground truth is available).
        message: what happened, in words.
        target_cluster: index of the chosen cluster in the clusters list (``-1`` none).
        grasp: ``[4, 4]`` chosen grasp, ``world <- hand`` (:mod:`bishtorch.grasp.hand`), or ``None``.
        grasp_frame: ``[4, 4]`` the same grasp as the robot's ``grasp_frame`` pose, or ``None``.
        grasp_score: its analytic score (``nan`` when none); grasp_rank: its rank among the candidates (``-1``).
        num_candidates: grasp candidates found; num_tried: candidates given to the motion planner.
        plan_status: the motion planner's status (``""`` when it did not run).
        trajectory: ``[N, 6]`` joint waypoints start -> pre-grasp -> grasp, or ``None``; approach_start: index
            of the pre-grasp in it.
        q_start: ``[6]`` the start configuration (last scan pose).
        seconds: per phase reached [s], keys of :data:`PHASES` (Table IV), plus ``fusion`` / ``occupancy`` / ``world``
            when they were measured.
        evaluation: ground-truth scoring (:func:`evaluate_grasp` and the cluster's match), ``{}`` without it.
    """

    category: str
    part: int
    part_name: str
    planned: bool = False
    success: bool | None = None
    cause: str | None = None
    message: str = ""
    target_cluster: int = -1
    grasp: Tensor | None = None
    grasp_frame: Tensor | None = None
    grasp_score: float = math.nan
    grasp_rank: int = -1
    num_candidates: int = 0
    num_tried: int = 0
    plan_status: str = ""
    trajectory: Tensor | None = None
    approach_start: int = -1
    q_start: Tensor | None = None
    seconds: dict[str, float] = field(default_factory=dict)
    evaluation: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready summary (tensors as lists)."""
        def lst(t):
            return None if t is None else t.detach().cpu().double().tolist()
        return {"category": self.category, "part": self.part, "part_name": self.part_name, "planned": self.planned,
                "success": self.success, "cause": self.cause, "message": self.message,
                "target_cluster": self.target_cluster, "grasp": lst(self.grasp), "grasp_frame": lst(self.grasp_frame),
                "grasp_score": None if math.isnan(self.grasp_score) else self.grasp_score,
                "grasp_rank": self.grasp_rank, "num_candidates": self.num_candidates, "num_tried": self.num_tried,
                "plan_status": self.plan_status, "trajectory": lst(self.trajectory),
                "approach_start": self.approach_start, "q_start": lst(self.q_start),
                "seconds": dict(self.seconds), "evaluation": dict(self.evaluation)}


# --- scene stages, robust per cluster ------------------------------------------------------------------------


# --- target choice -----------------------------------------------------------------------------------------------
def part_index(category: str, part: int | str, label_names: dict[str, tuple[str, ...]] | None = None
               ) -> tuple[int, str]:
    """``(label index, label name)`` of ``part`` in ``category`` (names: ``label_names``, default the procedural
    categories). Raises :class:`TaskError` for an unknown category or part."""
    names = dict(CATEGORIES if label_names is None else label_names)
    if category not in names:
        raise TaskError(f"unknown category {category!r}; expected one of {sorted(names)}")
    labels = tuple(names[category])
    if isinstance(part, str) and not part.lstrip("-").isdigit():
        if part not in labels:
            raise TaskError(f"category {category!r} has no part {part!r}; its parts: {', '.join(labels)}")
        return labels.index(part), part
    k = int(part)
    if not 0 <= k < len(labels):
        raise TaskError(f"part index {k} out of range for {category!r} ({len(labels)} parts)")
    return k, labels[k]


def _confidence_key(r: ClusterResult) -> tuple:
    """Sort key of a candidate cluster: (score ratio best / second best, -points, index); smaller = preferred."""
    s = r.scores.detach().double().cpu().flatten()
    if s.numel() == 0 or not bool(torch.isfinite(s.min())):
        return (math.inf, -len(r.cloud), r.index)
    v = s.sort().values
    best = float(v[0])
    second = float(v[1]) if v.numel() > 1 else math.inf
    if not math.isfinite(second):
        ratio = 0.0                       # a single finite score: no runner-up
    elif second <= 0:
        ratio = 1.0                       # both zero: a tie
    else:
        ratio = best / second
    return (ratio, -len(r.cloud), r.index)


def choose_target(clusters: list[ClusterResult], category: str) -> ClusterResult | None:
    """The most confident cluster categorized as ``category`` (module docstring's rule), or ``None``."""
    cands = [r for r in clusters if r.category == category]
    if not cands:
        return None
    return min(cands, key=_confidence_key)


# --- collision world ---------------------------------------------------------------------------------------------


# --- ground truth ------------------------------------------------------------------------------------------------
def evaluate_grasp(grasp: Tensor, surfels: SurfelMap, category: str, part: int, hand: HandCfg,
                   object_categories: dict[int, str]) -> dict:
    """Ground-truth check of one grasp (evaluation only).

    Args:
        grasp: ``[4, 4]`` ``world <- hand`` pose.
        surfels: the fused map with its ground-truth ``object_id`` / ``part_label`` ``[N]``.
        category, part: the request (part label index).
        hand: the hand of the closing region.
        object_categories: ground-truth category of each object id.

    Returns:
        ``{"closing_points", "closing_part_points", "closing_objects": {id: count}, "success"}``: success when
        the closing region holds a point labelled ``part`` of an object of ``category``.
    """
    pts = surfels.points.to(grasp.dtype)
    _, pi, _ = closing_region(grasp.reshape(1, 4, 4), pts, hand)
    oid, lab = surfels.object_id[pi].cpu(), surfels.part_label[pi].cpu()
    cat_ok = torch.tensor([object_categories.get(int(o), "") == category for o in oid.tolist()], dtype=torch.bool)
    good = cat_ok & (lab == part)
    ids, counts = oid.unique(return_counts=True)
    return {"closing_points": int(pi.numel()), "closing_part_points": int(good.sum()),
            "closing_objects": {str(int(i)): int(c) for i, c in zip(ids.tolist(), counts.tolist(), strict=True)},
            "success": bool(good.any())}


def _gt_observed(clusters: list[ClusterResult], category: str, object_categories: dict[int, str]) -> bool:
    return any(object_categories.get(int(r.object_id), "") == category for r in clusters)


# --- refinement (beyond the paper) -------------------------------------------------------------------------------
def _refined_plan(res: TaskResult, first, model, q0: Tensor, hand_poses: Tensor, frames: Tensor, scores: Tensor,
                  points: Tensor, part_points: Tensor, cfg: TaskCfg, robot: Robot) -> tuple:
    """Refine the best ``cfg.refine.num_grasps`` candidates (both turns, :func:`refine_grasps`), keep those whose
    hand boxes hold no scene point and whose closing region holds part points, and plan them. Returns the plan and
    the poses, frames and scores it indexes (the refined ones when they were planned, else ``first``, the failed
    plan, and the originals);
    ``res.evaluation["refine"]`` records what it did and cost."""
    from bishtorch.grasp.candidates import gripper_collision

    t0 = time.perf_counter()
    k = min(2 * cfg.refine.num_grasps, hand_poses.shape[0])
    ref = refine_grasps(hand_poses[:k], part_points, points, model, q0, cfg.hand, cfg.plan.approach_distance,
                        cfg.refine)
    T = ref.poses.to(hand_poses.dtype)
    free = ~gripper_collision(T[:, :3, :3], T[:, :3, 3], points.to(T.dtype), cfg.hand)
    gi, _, _ = closing_region(T, part_points.to(T.dtype), cfg.hand)
    holds = torch.zeros(k, dtype=torch.bool, device=T.device)
    holds[gi] = True
    keep = torch.nonzero(free & holds).flatten()
    info = {"refined": int(k), "kept": int(keep.numel()), "refine_s": ref.seconds,
            "cost_drop": float((ref.start_cost - ref.cost).mean()) if k else 0.0}
    pr, new = None, to_gripper_frame(T[keep], cfg.hand, "grasp_frame")
    if keep.numel():
        pr = plan_grasp(model, q0.to(robot.dtype), new.to(robot.dtype), cfg.plan)
        info["status"] = pr.status
    info["seconds"] = time.perf_counter() - t0
    res.seconds["refinement"] = info["seconds"]
    res.evaluation["refine"] = info
    if pr is None or not pr.success:
        return first, hand_poses, frames, scores
    res.evaluation["refined"] = True
    # a refined grasp keeps the score of the candidate it came from
    return pr, T[keep], new, scores[:k][keep]


# --- the task ----------------------------------------------------------------------------------------------------
def grasp_task(scene: SceneResult | tuple, occupancy: OccupancyGrid | None, robot: Robot, category: str,
               part: int | str, cfg: TaskCfg = TaskCfg(), *, q_scan: Tensor | None = None,
               object_categories: dict[int, str] | None = None, label_names: dict[str, tuple[str, ...]] | None = None,
               seconds: dict[str, float] | None = None, plan_unobserved: bool = False) -> TaskResult:
    """Plan "grasp the ``category`` by its ``part``" on a segmented scene (module docstring).

    Args:
        scene: a :class:`~bishtorch.task.flow.SceneResult` (its :meth:`~bishtorch.task.flow.SceneResult.phase_seconds`
            are the scene phases' times), or ``(surfels, segmentation, clusters)``:
            the fused map ``[N]``, the :class:`~bishtorch.perception.clusters.Segmentation` (or ``None`` when the
            extraction failed) and the :class:`~bishtorch.task.flow.ClusterResult` list (``index`` = the
            cluster's position in ``segmentation.clusters``).
        occupancy: the scan's occupancy grid (``None``: the task fails at motion planning).
        robot: the arm (its dtype / device are used for planning).
        category: requested category ``c*``.
        part: requested part ``l*``, label index or name (names: ``label_names``, default the procedural ones).
        cfg: settings.
        q_scan: ``[F, 6]`` joint states of the scan (the last one is the start); default ``scene.scan.q``.
        object_categories: ground truth ``{object id: category}`` for scoring (``None``: no scoring; taken from
            the clusters' ground-truth categories when ``scene`` is a ``SceneResult`` whose clusters carry them).
        label_names: part names per category (for ``part`` given by name).
        seconds: already measured phase times (e.g. ``fusion``) merged into the result.
        plan_unobserved: when the ground truth says the object was not observed, still run the pipeline's own
            stages (the cause stays ``not observed``), so that ``planned`` is what the pipeline saw: the
            look-again loop (:mod:`bishtorch.task.look_again`) decides from it, never from the ground truth.

    Returns:
        :class:`TaskResult` (never raises for bad scene / grid input).

    Raises:
        TaskError: unknown category or part.
    """
    k_part, part_name = part_index(category, part, label_names)
    res = TaskResult(category, k_part, part_name)
    res.seconds = {}
    if isinstance(scene, SceneResult):
        surfels, seg, clusters = scene.surfels, scene.segmentation, scene.clusters
        res.seconds.update(scene.phase_seconds())
        q_scan = scene.scan.q if q_scan is None and scene.scan is not None else q_scan
    else:
        surfels, seg, clusters = scene
    clusters = list(clusters or [])
    if seconds:
        res.seconds.update({k: float(v) for k, v in seconds.items()})
    if q_scan is not None:
        q_scan = torch.as_tensor(q_scan).reshape(-1, 6)
        res.q_start = q_scan[-1].clone()
    gt = object_categories is not None
    obj_cat = dict(object_categories or {})
    observed = (not gt) or _gt_observed(clusters, category, obj_cat)

    def fail(cause: str, msg: str) -> TaskResult:
        res.cause, res.message = (NOT_OBSERVED if not observed else cause), msg
        res.success = False if gt else None
        return res

    # 1. observation / classification
    if surfels is None or len(surfels) == 0 or seg is None or not seg.clusters:
        return fail(NOT_OBSERVED, "no object cluster in the scene")
    if not clusters:
        return fail(NOT_OBSERVED, f"none of the {len(seg.clusters)} clusters has the {MIN_POINTS} points BiSH-PA "
                                  "needs")
    if not observed and not plan_unobserved:
        return fail(NOT_OBSERVED, f"no cluster of a {category} with >= {MIN_POINTS} points (ground truth)")
    target = choose_target(clusters, category)
    if target is None:
        seen = ", ".join(sorted({r.category for r in clusters}))
        return fail(CLASSIFICATION, f"no cluster categorized as {category} (clusters categorized as {seen})")
    res.target_cluster = int(target.index)
    if gt:
        res.evaluation["target_object_id"] = int(target.object_id)
        res.evaluation["target_purity"] = float(target.purity)
        res.evaluation["target_true_category"] = obj_cat.get(int(target.object_id), "")
    cl = seg.clusters[target.index]
    rows = cl.index.to(surfels.points.device)
    # 2. segmentation: the target part
    labels = target.labels.to(rows.device)
    part_rows = rows[labels == k_part]
    res.evaluation["part_points"] = int(part_rows.numel())
    wrong_class = gt and obj_cat.get(int(target.object_id), "") != category
    if part_rows.numel() == 0:
        if wrong_class:
            return fail(CLASSIFICATION, f"cluster {target.index} categorized as {category} is a "
                                        f"{obj_cat.get(int(target.object_id), 'unknown object')}")
        return fail(SEGMENTATION, f"no point of cluster {target.index} labelled {part_name}")
    # 3. grasp planning on the part, collisions against the whole scene cloud
    t0 = time.perf_counter()
    pts, nrm = surfels.points, surfels.normals
    mask = torch.zeros(len(surfels), dtype=torch.bool, device=pts.device)
    mask[part_rows] = True
    try:
        scorer = AnalyticScorer(cfg.hand, cfg.quality)
        gp = plan_grasps(pts, nrm, mask, cfg.hand, cfg.candidates, scorer, f"{part_name} of cluster {target.index}")
    except (GraspError, ValueError, RuntimeError) as e:
        res.seconds["grasp_planning"] = time.perf_counter() - t0
        return fail(CLASSIFICATION if wrong_class else GRASP_PLANNING, f"grasp planning failed: {e}")
    res.seconds["grasp_planning"] = time.perf_counter() - t0
    res.num_candidates = len(gp.scores)
    res.evaluation["stage_counts"] = dict(gp.grasps.stage_counts)
    if res.num_candidates == 0:
        return fail(CLASSIFICATION if wrong_class else GRASP_PLANNING,
                    f"no grasp candidate on {part_name} ({part_rows.numel()} points; stages "
                    f"{gp.grasps.stage_counts})")
    # 4. motion planning, candidates in score order
    t0 = time.perf_counter()
    n_try = min(cfg.max_grasps, res.num_candidates)
    res.num_tried = n_try
    # the parallel gripper is symmetric under a half turn about its approach axis (hand x): each candidate is
    # tried as it is and turned, which moves the wrist camera to the other side (often off the table)
    turn = torch.diag(torch.tensor([1.0, -1.0, -1.0, 1.0], dtype=torch.float64, device=pts.device))
    base = gp.grasps.poses[:n_try].detach().double()
    hand_poses = torch.stack([base, base @ turn], 1).reshape(-1, 4, 4)  # [2 n_try, 4, 4]: g, g turned, ...
    frames = to_gripper_frame(hand_poses, cfg.hand, "grasp_frame")
    if occupancy is None or q_scan is None:
        res.seconds["motion_planning"] = time.perf_counter() - t0
        why = "no occupancy grid" if occupancy is None else "no start configuration (q_scan)"
        return fail(CLASSIFICATION if wrong_class else MOTION_PLANNING, f"motion planning impossible: {why}")
    try:
        tw = time.perf_counter()
        model = collision_world(occupancy, robot, cl.cloud.points, q_scan, cfg, seg.plane, surfels.points)
        res.seconds["world"] = time.perf_counter() - tw
        pr = plan_grasp(model, q_scan[-1].to(robot.dtype), frames.to(robot.dtype), cfg.plan)
    except (ValueError, RuntimeError) as e:
        res.seconds["motion_planning"] = time.perf_counter() - t0
        return fail(CLASSIFICATION if wrong_class else MOTION_PLANNING, f"motion planning failed: {e}")
    res.seconds["motion_planning"] = time.perf_counter() - t0
    res.plan_status = pr.status
    scores = gp.scores[:n_try].repeat_interleave(2)
    if not pr.success and cfg.refine is not None:
        pr, hand_poses, frames, scores = _refined_plan(res, pr, model, q_scan[-1], hand_poses, frames, scores,
                                                       pts, pts[part_rows], cfg, robot)
        res.plan_status = pr.status
    if not pr.success:
        return fail(CLASSIFICATION if wrong_class else MOTION_PLANNING,
                    f"no collision-free reachable trajectory to any of {n_try} grasps ({pr.status})")
    g = int(pr.grasp_index)
    rank = g // 2 if not res.evaluation.get("refined") else -1
    res.planned = True
    res.grasp, res.grasp_frame = hand_poses[g].clone(), frames[g].clone()
    res.grasp_score, res.grasp_rank = float(scores[g]), rank
    res.evaluation["grasp_turned"] = bool(g % 2)
    res.trajectory, res.approach_start = pr.q.detach().cpu().clone(), int(pr.approach_start)
    res.evaluation["plan_method"] = pr.method
    res.message = (f"{'refined ' if rank < 0 else ''}grasp {g // 2}{' (turned half a turn)' if g % 2 else ''} "
                   f"(score {res.grasp_score:.3f}) reached via {pr.method}")
    if not gt:
        return res
    # 5. ground-truth scoring (never used above for planning)
    ev = evaluate_grasp(res.grasp.to(surfels.points.dtype), surfels, category, k_part, cfg.hand, obj_cat)
    res.evaluation.update(ev)
    if wrong_class:
        return fail(CLASSIFICATION, f"planned a grasp on cluster {target.index}, a "
                                    f"{obj_cat.get(int(target.object_id), 'unknown object')}, not a {category}")
    if not observed:
        return fail(NOT_OBSERVED, f"planned a grasp, but no cluster of a {category} has >= {MIN_POINTS} points "
                                  "(ground truth)")
    if not ev["success"]:
        return fail(SEGMENTATION, f"the closing region holds {ev['closing_points']} points, none of the "
                                  f"{category}'s {part_name} (ground truth)")
    res.success, res.cause = True, None
    return res


def grasp_scene(scene: SceneResult, cam: CameraCfg, category: str, part: int | str, occupancy: OccupancyCfg,
                cfg: TaskCfg, q_scan: Tensor, robot: Robot | None = None,
                label_names: dict[str, tuple[str, ...]] | None = None) -> TaskResult:
    """The grasp and motion stages on a segmented scan: the occupancy grid of ``scene.scan``'s frames, then
    :func:`grasp_task` (no ground truth: the pipeline's own view). ``seconds`` of the result: the task's phases,
    ``fusion`` and the steps outside the task (``robot``, ``occupancy``).

    Raises:
        TaskError: unknown category or part.
    """
    sec: dict[str, float] = {}
    t = time.perf_counter()
    robot = robot or Robot.load(dtype=torch.float32)
    sec["robot"] = time.perf_counter() - t
    t = time.perf_counter()
    occ = build_occupancy(scene.scan.frames.depth, scene.scan.poses, cam, occupancy)
    sec["occupancy"] = time.perf_counter() - t
    res = grasp_task(scene, occ, robot, category, part, cfg, q_scan=q_scan, label_names=label_names,
                     seconds={"fusion": scene.seconds.get("fuse", 0.0)})
    res.seconds.update(sec)
    return res
