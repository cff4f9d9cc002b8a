"""The paper's part-based grasping trials in simulation (Sec. IV-B, Fig. 11-12, Table IV).

24 trials (``trials_per_category`` per category of jug, cup, fourleg, hammer). Trial ``k`` of category ``c`` places
two procedural objects on the table (seeded): the target, object ``i = k mod n`` of category ``c`` of the RD-like
composition (:func:`bishtorch.task.rd_build.rd_objects`, names ``{category}_{i:04d}``), and a distractor of another
category (the next category in the list, shifted by ``i mod 3``; when the two do not fit on the table together, the
next object of the distractor's category is taken, recorded as ``distractor``). The scene is scanned once along the
full scan path; the prefixes of 25 / 50 / 75 / 100 % of the path (:func:`~bishtorch.scene.scan_path.partial_path`,
:meth:`~bishtorch.sensor.frames.Scan.prefix`) are fused, an occupancy grid is built from the same frames, and the
scene stages (:func:`bishtorch.task.flow.segment_map`, error policy ``"record"``) and
:func:`bishtorch.task.grasp_task` run with the viewpoint-aware filter on and off. The task part per category is
``parts`` (default: cup / jug / hammer ``handle``, fourleg ``head``, as in the paper's Fig. 13 real-robot
experiment: the procedural fourleg's legs reach down to the table, where a 2 cm occupancy grid leaves no room for
the fingers).

The BiSH-PA bank of a trial is built from the simulated RD-like dataset (``rd_root``, level ``rd_fraction``)
minus the two objects of the scene (the paper: "the RD dataset minus the point clouds that correspond to the
objects currently in the workspace"). When that dataset is not built, the bank is made of surfel clouds sampled
from the same procedural objects (same generator and seeds, complete surfaces rather than scans), minus the
scene's two; ``bank_source`` in every result says which.

Variants (:data:`VARIANTS`, each a run of every level; ``TrialsCfg.variants`` picks them):

- ``filter`` / ``no_filter``: the paper's pipeline with the viewpoint-aware filter on / off (trajectory
  optimisation, then the hand-written RRT-Connect, no budget; Fig. 11's two series);
- ``ompl_budget``: + OMPL's RRT-Connect as the sampling fallback, a planning budget per task (``plan_budget_s``,
  on the clock ``plan_budget_clock``) and the grasps planned in groups of ``plan_group`` (one transit search to
  the pre-grasps of all the grasps of a group);
- ``look_again``: + up to ``look_again.max_views`` extra views (:mod:`bishtorch.task.look_again`; the frames
  are ray-cast from the same scene, with their own noise seed);
- ``refine``: + grasp refinement through the kinematics when no candidate is reachable
  (:mod:`bishtorch.task.refine`), as the last resort: a task the ``look_again`` variant planned keeps that result;
  the others are run again with refinement at every attempt (before each look-again view).

The additions are cumulative and run on the filter-on segmentation of the same fused map; ``look_again`` keeps the
``ompl_budget`` result of a task that one planned (it only acts on a failure), ``refine`` the ``look_again`` one
(``evaluation["reused_from"]`` says so). Every planned grasp of every variant is also checked in MuJoCo (``physics``;
:func:`bishtorch.grasp.physics.simulate_grasp` on the target object's mesh pieces, CoACD-decomposed and cached,
the table and the gripper at the grasp pose): a second success column beside the geometric one.

Results: one JSON per trial (``<out>/trials/trial_XX.json``, written atomically; a finished trial with the same
settings key is skipped on a rerun, so a stopped run resumes) and ``<out>/summary.json`` (:func:`summarize`):
successes per completeness level and variant (Fig. 11), failures by cause (Fig. 12), physics successes and
causes, the planner's statuses of the motion-planning failures, what look-again and refinement did and cost, and
the time per phase, mean and std (Table IV, over the ``filter`` runs).
"""

import hashlib
import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm.auto import tqdm

from bishtorch.data.procedural import CATEGORIES, RD_PROPORTIONS
from bishtorch.data.surfels import SurfelCfg, mesh_to_surfels
from bishtorch.grasp.physics import PhysicsCfg, pieces_from_mesh, simulate_grasp
from bishtorch.perception.clusters import ClusterCfg
from bishtorch.perception.fusion import FusionCfg
from bishtorch.perception.occupancy import OccupancyCfg, build_occupancy
from bishtorch.perception.stages import fuse_scan
from bishtorch.perception.viewpoint_filter import ViewFilterCfg
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.plan.budget import BudgetClock
from bishtorch.provenance import metadata, read_json, write_json
from bishtorch.scene.noise import NoiseCfg
from bishtorch.scene.scan import simulate_scan
from bishtorch.scene.scan_path import ScanPath, ScanPathCfg, make_scan_path, partial_path
from bishtorch.scene.tabletop import SceneCfg, make_scene
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import SceneError
from bishtorch.task import (
    CAUSES,
    MOTION_PLANNING,
    NO_VIEW,
    NOT_OBSERVED,
    PHASES,
    LookAgainCfg,
    RefineCfg,
    SceneStagesCfg,
    TaskCfg,
    TaskResult,
    grasp_task,
    look_again,
    part_index,
    segment_map,
)

__all__ = ["TrialsCfg", "TrialSpec", "trial_specs", "bank_clouds", "run_trial", "run_trials", "summarize",
           "PAPER_PARTS", "VARIANTS", "level_key"]

TRIAL_SCHEMA = 1        # trial files are sealed; a damaged one is run again
PAPER_PARTS = {"jug": "handle", "cup": "handle", "fourleg": "head", "hammer": "handle"}
# variant key -> its description, in the order they build on each other
VARIANTS = {"filter": "paper's pipeline, filter on", "no_filter": "paper's pipeline, filter off",
            "ompl_budget": "+ OMPL, planning budget", "look_again": "+ look-again views",
            "refine": "+ grasp refinement"}


@dataclass(frozen=True)
class TrialsCfg:
    """Settings of the grasping trials (typed; ``configs/trials.yaml`` is the Hydra face).

    Attributes:
        out: output folder (``trials/trial_XX.json``, ``summary.json``).
        categories: the categories, in trial order.
        trials_per_category: trials per category (paper: 6).
        parts: task part (label name) per category.
        fractions: scan completeness levels (fractions of the scan path).
        seed: scene placement and noise seed base.
        max_trials: run only the first this many trials (``None`` = all).
        camera: the depth camera; scan: the scan path (its ``poses_per_arc`` sets the number of scan poses).
        noise: depth noise (``None`` = noise-free).
        fusion, clusters: TSDF fusion and clustering.
        view_filter: the viewpoint-aware filter of the "filter on" runs.
        occupancy: the occupancy grid (workspace box up to 0.4 m above the table: the objects are lower, and
            the grid's top layers, seen by few rays, would otherwise be speckled with unknown voxels).
        segmenter: BiSH-PA settings of the bank and the test clouds.
        task: grasp and motion planning.
        scene: table and placement.
        rd_root: the simulated RD-like dataset for the bank; rd_fraction: its level used.
        bank_surfels: surfel sampling of the fallback bank (procedural clouds).
        variants: the variants run (keys of :data:`VARIANTS`, module docstring).
        paper_sampler: the sampling fallback of the paper's pipeline (``filter``, ``no_filter``).
        plan_budget_s: the planning budget of ``ompl_budget`` and after [s]; plan_budget_clock: its clock
            (``"cpu"``: the process's CPU time, so that the budget buys the same search whatever else the machine
            runs and the variants stay comparable; ``"wall"``: what a robot would wait; :mod:`bishtorch.plan.budget`);
            plan_group: grasps planned together from ``ompl_budget`` on (``PlanCfg.group``: one transit search to
            the pre-grasps of ``plan_group`` grasps; the paper's pipeline plans one grasp at a time).
        look_again: the look-again views; refine: the grasp refinement.
        physics: the MuJoCo check (``None`` = no physics column); a hand up to 5 mm inside the object at the
            start still counts as placed (the grasps come from the fused surface, which lies within a few mm of
            the mesh, and CoACD's pieces stand up to its concavity threshold outside it); physics_decompose: how
            non-convex part components become convex pieces (``coacd``, cached, or their ``hull``).
        threads: torch CPU threads (``None`` = leave as is).
        progress: progress bar.
    """

    out: str = "outputs/trials"
    categories: tuple[str, ...] = ("jug", "cup", "fourleg", "hammer")
    trials_per_category: int = 6
    parts: dict[str, str] = field(default_factory=lambda: dict(PAPER_PARTS))
    fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
    seed: int = 0
    max_trials: int | None = None
    camera: CameraCfg = field(default_factory=CameraCfg)
    scan: ScanPathCfg = field(default_factory=ScanPathCfg)
    noise: NoiseCfg | None = field(default_factory=NoiseCfg)
    fusion: FusionCfg = field(default_factory=lambda: FusionCfg(pixel_stride=2))
    clusters: ClusterCfg = field(default_factory=ClusterCfg)
    view_filter: ViewFilterCfg = field(default_factory=ViewFilterCfg)
    occupancy: OccupancyCfg = field(default_factory=lambda: OccupancyCfg(hi=(1.35, 0.5, 0.4), ray_stride=4))
    segmenter: SegmenterCfg = field(default_factory=SegmenterCfg)
    task: TaskCfg = field(default_factory=TaskCfg)
    scene: SceneCfg = field(default_factory=SceneCfg)
    rd_root: str = "outputs/rd_sim"
    rd_fraction: float = 1.0
    bank_surfels: SurfelCfg = field(default_factory=lambda: SurfelCfg(method="sample", num_points=3000,
                                                                      half_diagonal_m=None, radius_rule="knn"))
    variants: tuple[str, ...] = tuple(VARIANTS)
    paper_sampler: Literal["rrt", "ompl"] | None = "rrt"
    plan_budget_s: float = 5.0
    plan_budget_clock: BudgetClock = "cpu"
    plan_group: int = 8
    look_again: LookAgainCfg = field(default_factory=LookAgainCfg)
    refine: RefineCfg = field(default_factory=RefineCfg)
    physics: PhysicsCfg | None = field(default_factory=lambda: PhysicsCfg(max_start_penetration=0.005))
    physics_decompose: Literal["coacd", "hull"] = "coacd"
    threads: int | None = None
    progress: bool = True

    def __post_init__(self):
        unknown = [v for v in self.variants if v not in VARIANTS]
        if unknown or not self.variants:
            raise ValueError(f"unknown variants {unknown}; choose from {list(VARIANTS)}")
        if not self.plan_budget_s > 0:
            raise ValueError(f"plan_budget_s must be positive, got {self.plan_budget_s}")
        if not (isinstance(self.plan_group, int) and self.plan_group >= 1):
            raise ValueError(f"plan_group must be an integer >= 1, got {self.plan_group!r}")
        if self.trials_per_category < 1 or not self.categories:
            raise ValueError("need trials_per_category >= 1 and at least one category")
        if len(self.categories) < 2:
            raise ValueError("a trial needs a distractor of another category: give at least two categories")
        for c in self.categories:
            if c not in self.parts:
                raise ValueError(f"no task part for category {c!r} in parts {self.parts}")
            part_index(c, self.parts[c])
            if RD_PROPORTIONS.get(c, 0) < 1:
                raise ValueError(f"category {c!r} is not one of {sorted(RD_PROPORTIONS)}")
        if not self.fractions or any(not 0 < f <= 1 for f in self.fractions):
            raise ValueError(f"fractions must lie in (0, 1], got {self.fractions}")

    def task_cfg(self, variant: str) -> TaskCfg:
        """The grasp-and-motion settings of a variant (module docstring)."""
        plan = self.task.plan
        if variant in ("filter", "no_filter"):
            return replace(self.task, plan=replace(plan, sampler=self.paper_sampler, budget_s=None, group=1),
                           refine=None)
        plan = replace(plan, sampler="ompl", budget_s=self.plan_budget_s, budget_clock=self.plan_budget_clock,
                       group=self.plan_group)
        return replace(self.task, plan=plan, refine=self.refine if variant == "refine" else None)

    def stages(self, view_filter: bool = True) -> SceneStagesCfg:
        """The scene stages of a run, with the viewpoint-aware filter or without (``view_filter=False``)."""
        return SceneStagesCfg(self.fusion, self.clusters, self.view_filter if view_filter else None)

    def key(self) -> str:
        """Digest of the settings that change a trial's result (not ``out``, ``max_trials``, threads, progress)."""
        from bishtorch.config.convert import to_dict

        d = to_dict(replace(self, out="", max_trials=None, threads=None, progress=False))
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class TrialSpec:
    """One trial: the target (category, part, object name) and the distractor, with the scene seed."""

    index: int
    category: str
    part: str
    target: str
    distractor: str
    seed: int


def level_key(fraction: float) -> str:
    """``0.25 -> "25"`` (percent of the scan path)."""
    return str(round(100 * fraction))


def trial_specs(cfg: TrialsCfg) -> list[TrialSpec]:
    """The trials in order (module docstring); objects are the RD-like composition's names."""
    cats = list(cfg.categories)
    out = []
    for ci, c in enumerate(cats):
        for i in range(cfg.trials_per_category):
            k = ci * cfg.trials_per_category + i
            other = cats[(ci + 1 + i % max(1, min(3, len(cats) - 1))) % len(cats)]
            if other == c:
                other = cats[(ci + 1) % len(cats)]
            n_t, n_d = RD_PROPORTIONS[c], RD_PROPORTIONS[other]
            seed = int(np.random.SeedSequence([cfg.seed, 11, k]).generate_state(1, np.uint32)[0])
            out.append(TrialSpec(k, c, cfg.parts[c], f"{c}_{i % n_t:04d}", f"{other}_{(i + k) % n_d:04d}", seed))
    return out


_MESHES: dict = {}


def _meshes() -> dict:
    """The RD-like procedural objects by name (seed 0, :data:`RD_PROPORTIONS`)."""
    if not _MESHES:
        from bishtorch.task.rd_build import RDSimCfg, rd_objects

        _MESHES.update({m.name: m for m in rd_objects(RDSimCfg())})
    return _MESHES


def bank_clouds(cfg: TrialsCfg, exclude: set[str]) -> tuple[list, str]:
    """The bank's labelled clouds minus ``exclude`` (object names) and the bank source, in words."""
    root = Path(cfg.rd_root)
    if (root / "manifest.json").is_file():
        from bishtorch.data.rd_sim import RDSimDataset

        ds = RDSimDataset(root, cfg.rd_fraction, list(cfg.categories))
        keep = [i for i, n in enumerate(ds.names) if n not in exclude]
        return [ds.cloud(i) for i in keep], f"simulated RD-like dataset {root} (level {cfg.rd_fraction})"
    meshes = [m for n, m in _meshes().items() if m.category in cfg.categories and n not in exclude]
    clouds = [mesh_to_surfels(m, cfg.bank_surfels) for m in meshes]
    return clouds, ("procedural objects of the RD-like composition (complete sampled surfaces; "
                    f"{root} not built)")


def _result_row(res: TaskResult, fraction: float, filt: bool, frames: int, extra: dict) -> dict:
    d = res.to_dict()
    d.update({"fraction": fraction, "level": level_key(fraction), "filter": filt, "frames": frames, **extra})
    return d


def run_trial(spec: TrialSpec, cfg: TrialsCfg, path=None, robot=None) -> dict:
    """One trial at every level, filter on and off; returns the JSON record (module docstring)."""
    from bishtorch.robot.kinematics import Robot

    t_trial = time.perf_counter()
    robot = robot or Robot.load(dtype=torch.float32)
    path = path or make_scan_path(cfg.scan)
    meshes = _meshes()
    target = meshes[spec.target]
    # the distractor of the spec, else (when the two do not fit on the table) the next objects of its category
    d_cat, d_i = spec.distractor.rsplit("_", 1)
    n_d = RD_PROPORTIONS[d_cat]
    names = [f"{d_cat}_{(int(d_i) + j) % n_d:04d}" for j in range(n_d)]
    scene, distractor = None, spec.distractor
    for name in names:
        for attempt in range(5):
            try:
                scene = make_scene([target, meshes[name]], spec.seed + attempt, cfg.scene)
                break
            except ValueError:
                continue
        if scene is not None:
            distractor = name
            break
    rec = {"spec": spec.__dict__, "key": cfg.key(), "meta": metadata(), "results": [], "complete": False,
           "distractor": distractor}
    if scene is None:
        rec["error"] = "the target and no distractor of its category fit on the table together"
        return rec
    t0 = time.perf_counter()
    clouds, source = bank_clouds(cfg, {spec.target, distractor})
    segmenter = BishSegmenter.build(clouds, cfg.segmenter)
    rec["bank_source"], rec["bank_objects"] = source, len(clouds)
    rec["seconds"] = {"bank": time.perf_counter() - t0}
    obj_cat = {o.object_id: o.category for o in scene.objects}
    t0 = time.perf_counter()
    scan = simulate_scan(scene, path, cfg.camera, cfg.noise, spec.seed)
    rec["seconds"]["scan"] = time.perf_counter() - t0
    check = _physics_check(cfg, target, next(o for o in scene.objects if o.category == spec.category), spec)
    cap_noise = 0

    def capture(q: torch.Tensor):
        nonlocal cap_noise
        cap_noise += 1
        T = robot.frame_pose(q.reshape(1, 6).to(robot.dtype), "camera_optical").detach().double()
        view = ScanPath(q.reshape(1, 6).double(), T, T, cfg.scan)
        return simulate_scan(scene, view, cfg.camera, cfg.noise, spec.seed + 7919 * cap_noise)

    def segment(surfels, poses):
        return segment_map(surfels, poses, segmenter, cfg.stages(True), scene, "record", cfg.task.min_cluster_points)

    for frac in cfg.fractions:
        n = len(partial_path(path, frac))
        sub = scan.prefix(n)
        t0 = time.perf_counter()
        try:
            fused = fuse_scan(sub, cfg.camera, cfg.fusion)
        except SceneError as e:
            fused, why = None, str(e)
        t_fuse = time.perf_counter() - t0
        t0 = time.perf_counter()
        occ = build_occupancy(sub.frames.depth, sub.poses, cfg.camera, cfg.occupancy)
        t_occ = time.perf_counter() - t0
        gt_points = {} if fused is None else {
            str(o.object_id): int((fused.object_id == o.object_id).sum()) for o in scene.objects}
        staged: dict[bool, object] = {}
        done: dict[str, TaskResult] = {}
        for variant in cfg.variants:
            filt = variant != "no_filter"
            tcfg = cfg.task_cfg(variant)
            if fused is None:
                res = TaskResult(spec.category, *part_index(spec.category, spec.part), success=False,
                                 cause=NOT_OBSERVED, message=f"fusion failed: {why}")
                stages = None
            else:
                if filt not in staged:
                    staged[filt] = segment_map(fused, sub.poses, segmenter, cfg.stages(filt), scene, "record",
                                               cfg.task.min_cluster_points)
                stages = staged[filt]
                res = _variant_result(variant, done, stages, occ, robot, spec, tcfg, cfg, sub, obj_cat, capture,
                                      segment)
            done[variant] = res
            clusters_info = [] if stages is None else [
                {"index": r.index, "points": len(r.cloud), "object_id": r.object_id, "purity": r.purity,
                 "category": r.category, "scores": r.scores.tolist(), "views": int(r.views.sum())}
                for r in stages.clusters]
            if stages is not None and stages.error:
                res.evaluation["extraction_error"] = stages.error
            res.seconds.update({"fusion": t_fuse, "occupancy": t_occ})
            row = _result_row(res, frac, filt, n, {"variant": variant, "clusters": clusters_info,
                                                   "gt_points": gt_points})
            if check is not None and res.planned:
                row["physics"] = check(res.grasp)
            rec["results"].append(row)
    rec["seconds"]["total"] = time.perf_counter() - t_trial
    rec["complete"] = True
    return rec


def _variant_result(variant: str, done: dict, stages, occ, robot, spec: TrialSpec, tcfg: TaskCfg, cfg: TrialsCfg,
                    sub, obj_cat: dict, capture, segment) -> TaskResult:
    """One variant's task result on the segmented map (module docstring: a planned task of the variant before is
    kept)."""
    import copy

    prev = {"look_again": "ompl_budget", "refine": "look_again"}.get(variant)
    if prev in done and done[prev].planned:
        res = copy.deepcopy(done[prev])
        res.evaluation["reused_from"] = prev
        return res
    paper = variant in ("filter", "no_filter")
    res = grasp_task(stages, occ, robot, spec.category, spec.part, tcfg, q_scan=sub.q, object_categories=obj_cat,
                     plan_unobserved=not paper)
    if variant in ("look_again", "refine"):
        res = look_again(res, stages, sub, occ, robot, spec.category, spec.part, tcfg, cfg.look_again,
                         cam=cfg.camera, capture=capture, fuse=lambda sc: fuse_scan(sc, cfg.camera, cfg.fusion),
                         segment=segment,
                         q_moves=sub.q, object_categories=obj_cat)
    return res


def _physics_check(cfg: TrialsCfg, target, obj, spec: TrialSpec):
    """``grasp [4, 4] -> physics record`` for the trial's target object (``None`` without physics), memoised on the
    grasp pose (variants that share a grasp share its simulation)."""
    if cfg.physics is None:
        return None
    pieces = pieces_from_mesh(target.vertices, target.faces, target.face_labels, obj.pose, cfg.physics_decompose)
    k_part = part_index(spec.category, spec.part)[0]
    pcfg = replace(cfg.physics, table_height=float(cfg.scene.table_center[2]))
    memo: dict = {}

    def check(grasp: torch.Tensor) -> dict:
        key = tuple(round(float(v), 9) for v in grasp.detach().double().flatten().tolist())
        if key not in memo:
            r = simulate_grasp(pieces, grasp, k_part, cfg.task.hand, pcfg)
            memo[key] = {"success": r.success, "cause": r.cause, "message": r.message,
                         "rise": None if math.isnan(r.rise) else r.rise, "touched_parts": list(r.touched_parts),
                         "steps": r.steps, "seconds": dict(r.seconds)}
        return dict(memo[key])

    return check


def _trial_file(out: Path, k: int) -> Path:
    return out / "trials" / f"trial_{k:02d}.json"


def run_trials(cfg: TrialsCfg) -> dict:
    """Run (or resume) every trial, write the per-trial JSONs and ``summary.json``; returns the summary."""
    from bishtorch.robot.kinematics import Robot

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    out = Path(cfg.out)
    specs = trial_specs(cfg)
    if cfg.max_trials is not None:
        specs = specs[:cfg.max_trials]
    key = cfg.key()
    todo = []
    for s in specs:
        f = _trial_file(out, s.index)
        if f.is_file():
            try:
                old = read_json(f, seal=TRIAL_SCHEMA)
                if old.get("complete") and old.get("key") == key:
                    continue
            except (ValueError, OSError):
                pass                                           # torn or altered: run the trial again
        todo.append(s)
    robot = Robot.load(dtype=torch.float32)
    path = make_scan_path(cfg.scan) if todo else None
    for s in tqdm(todo, desc="grasping trials", unit="trial", disable=not cfg.progress):
        write_json(_trial_file(out, s.index), run_trial(s, cfg, path, robot), seal=TRIAL_SCHEMA)
    summary = summarize(out, [s.index for s in specs], key)
    summary["cfg_key"], summary["ran"], summary["skipped"] = key, len(todo), len(specs) - len(todo)
    summary["setup"] = {"camera": f"{cfg.camera.width} x {cfg.camera.height}",
                        "scan_poses": cfg.scan.poses_per_arc * len(cfg.scan.elevations_deg),
                        "r_octree_m": cfg.occupancy.resolution, "max_grasps": cfg.task.max_grasps,
                        "plan_budget_s": cfg.plan_budget_s, "plan_budget_clock": cfg.plan_budget_clock,
                        "plan_group": cfg.plan_group}
    write_json(out / "summary.json", summary)
    return summary


def _stats(v: list[float]) -> dict:
    if not v:
        return {"mean_s": None, "std_s": None, "n": 0}
    a = np.asarray(v, np.float64)
    return {"mean_s": float(a.mean()), "std_s": float(a.std(ddof=1)) if len(a) > 1 else 0.0, "n": int(len(a))}


def _variant(row: dict) -> str:
    """A row's variant (files written before the variants existed: by their filter flag)."""
    return row.get("variant") or ("filter" if row["filter"] else "no_filter")


def _count(d: dict, *keys) -> None:
    for k in keys[:-1]:
        d = d.setdefault(k, {})
    d[keys[-1]] = d.get(keys[-1], 0) + 1


def summarize(out: str | Path, indices: list[int] | None = None, key: str | None = None) -> dict:
    """Collect the trial JSONs of ``out`` into the summary (Fig. 11, Fig. 12, Table IV, the additions).

    Returns:
        ``{"trials", "levels", "variants", "variant_names", "successes": {variant: {level: n}},
        "successes_by_category": {variant: {category: {level: n}}}, "failures": {variant: {level: {cause: n}}},
        "physics_successes": {variant: {level: n}}, "physics_failures": {variant: {level: {cause: n}}} (a physics
        cause for a planned grasp, else the task's cause), "plan_status": {variant: {level: {status: n}}} (the
        motion-planning failures), "look_again": {variant: {level: {...}}}, "refine": {variant: {level: {...}}},
        "times": {phase: {mean_s, std_s, n}} (``filter`` runs), "times_all": (all runs), "times_by_variant":
        {variant: {phase: {mean_s, std_s, n, median_s, max_s}}}, "bank_source", "parts", "trial_seconds": wall
        time of a whole trial (every level and variant) {mean_s, std_s, n, median_s, max_s}, "devices", "load_avg_max":
        the highest 1-minute load average at a trial's start}``.
    """
    out = Path(out)
    files = sorted((out / "trials").glob("trial_*.json"))
    recs = []
    for f in files:
        r = read_json(f)
        if not r.get("complete") or (key is not None and r.get("key") != key):
            continue
        if indices is not None and r["spec"]["index"] not in indices:
            continue
        recs.append(r)
    levels = sorted({row["level"] for r in recs for row in r["results"]}, key=float)
    present = {_variant(row) for r in recs for row in r["results"]}
    variants = [v for v in VARIANTS if v in present] or ["filter", "no_filter"]
    zero = lambda: {v: {lv: 0 for lv in levels} for v in variants}  # noqa: E731
    succ, phys = zero(), zero()
    by_cat: dict = {v: {} for v in variants}
    fail = {v: {lv: {c: 0 for c in CAUSES} for lv in levels} for v in variants}
    phys_fail: dict = {v: {lv: {} for lv in levels} for v in variants}
    status: dict = {v: {lv: {} for lv in levels} for v in variants}
    la = {v: {lv: {"triggered": 0, "views": 0, "succeeded_after_views": 0, "no_view": 0} for lv in levels}
          for v in variants}
    la_choose: list[float] = []
    la_seconds: dict = {v: [] for v in variants}
    ref = {v: {lv: {"runs": 0, "planned_refined": 0, "rescued": 0, "physics_rescued": 0} for lv in levels}
           for v in variants}
    ref_seconds: dict = {v: [] for v in variants}
    times = {p: [] for p in PHASES}
    times_all = {p: [] for p in (*PHASES, "fusion", "occupancy")}
    by_variant: dict = {v: {p: [] for p in (*PHASES, "refinement", "look_again")} for v in variants}
    for r in recs:
        cat = r["spec"]["category"]
        for row in r["results"]:
            v, lv = _variant(row), row["level"]
            if v not in succ:
                continue
            by_cat[v].setdefault(cat, {x: 0 for x in levels})
            if row["success"]:
                succ[v][lv] += 1
                by_cat[v][cat][lv] += 1
            elif row["cause"] in CAUSES:
                fail[v][lv][row["cause"]] += 1
            if row["cause"] == MOTION_PLANNING:
                _count(status[v][lv], row.get("plan_status") or "?")
            ph = row.get("physics")
            if ph is not None and ph["success"]:
                phys[v][lv] += 1
            else:
                _count(phys_fail[v][lv], ph["cause"] if ph is not None else (row["cause"] or "not checked"))
            ev = row.get("evaluation", {})
            log = ev.get("look_again")
            if log is not None and "reused_from" not in ev:
                la_seconds[v].append(row["seconds"].get("look_again", 0.0))
                if log["reason_first"]:
                    la[v][lv]["triggered"] += 1
                la[v][lv]["views"] += sum(1 for x in log["views"] if "scan_s" in x)
                la[v][lv]["no_view"] += int(log["stopped"] == NO_VIEW)
                la_choose += [x["choose_s"] for x in log["views"] if "choose_s" in x]
                if row["success"] and any("scan_s" in x for x in log["views"]):
                    la[v][lv]["succeeded_after_views"] += 1
            if "refine" in ev and "reused_from" not in ev:
                ref[v][lv]["runs"] += 1
                ref_seconds[v].append(ev["refine"]["seconds"])
            if ev.get("refined"):
                ref[v][lv]["planned_refined"] += 1
                ref[v][lv]["rescued"] += int(bool(row["success"]))
                ref[v][lv]["physics_rescued"] += int(bool(ph is not None and ph["success"]))
            for p in times_all:
                x = row["seconds"].get(p)
                if x is not None and math.isfinite(x):
                    times_all[p].append(x)
                    if v == "filter" and p in times:
                        times[p].append(x)
            for p in by_variant[v]:
                x = row["seconds"].get(p)
                if x is not None and math.isfinite(x):
                    by_variant[v][p].append(x)
    ext = lambda xs: {**_stats(xs), "median_s": float(np.median(xs)) if xs else None,  # noqa: E731
                      "max_s": float(max(xs)) if xs else None}
    return {"trials": len(recs), "levels": levels, "variants": variants,
            "variant_names": {v: VARIANTS[v] for v in variants}, "successes": succ, "successes_by_category": by_cat,
            "failures": fail, "causes": list(CAUSES), "physics_successes": phys, "physics_failures": phys_fail,
            "plan_status": status, "look_again": la, "look_again_choose_s": ext(la_choose),
            "look_again_seconds": {v: ext(x) for v, x in la_seconds.items() if x}, "refine": ref,
            "refine_seconds": {v: ext(x) for v, x in ref_seconds.items() if x},
            "times": {p: _stats(x) for p, x in times.items()},
            "times_all": {p: _stats(x) for p, x in times_all.items()},
            "times_by_variant": {v: {p: ext(x) for p, x in d.items()} for v, d in by_variant.items()},
            "bank_source": sorted({r.get("bank_source", "") for r in recs}),
            "parts": {r["spec"]["category"]: r["spec"]["part"] for r in recs},
            "trial_seconds": ext([float(r["seconds"]["total"]) for r in recs if "total" in r.get("seconds", {})]),
            "devices": sorted({str((r.get("meta") or {}).get("device_name", "unknown")) for r in recs}),
            "load_avg_max": max((float(r["meta"]["load_avg"][0]) for r in recs
                                 if (r.get("meta") or {}).get("load_avg")), default=None),
            "label_names": {c: list(CATEGORIES[c]) for c in CATEGORIES}}
