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

Results: one JSON per trial (``<out>/trials/trial_XX.json``, written atomically; a finished trial with the same
settings key is skipped on a rerun) and ``<out>/summary.json`` (:func:`summarize`): successes per completeness
level with and without the filter (Fig. 11), failures by cause (Fig. 12), time per phase, mean and std (Table
IV, over the filter-on runs).
"""

import hashlib
import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from bishtorch.data.procedural import CATEGORIES, RD_PROPORTIONS
from bishtorch.data.surfels import SurfelCfg, mesh_to_surfels
from bishtorch.perception.clusters import ClusterCfg
from bishtorch.perception.fusion import FusionCfg
from bishtorch.perception.occupancy import OccupancyCfg, build_occupancy
from bishtorch.perception.stages import fuse_scan
from bishtorch.perception.viewpoint_filter import ViewFilterCfg
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.provenance import metadata, read_json, write_json
from bishtorch.scene.noise import NoiseCfg
from bishtorch.scene.scan import simulate_scan
from bishtorch.scene.scan_path import ScanPathCfg, make_scan_path, partial_path
from bishtorch.scene.tabletop import SceneCfg, make_scene
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import SceneError
from bishtorch.task import (
    CAUSES,
    NOT_OBSERVED,
    PHASES,
    SceneStagesCfg,
    TaskCfg,
    TaskResult,
    grasp_task,
    part_index,
    segment_map,
)

__all__ = ["TrialsCfg", "TrialSpec", "trial_specs", "bank_clouds", "run_trial", "run_trials", "summarize",
           "PAPER_PARTS", "level_key"]

TRIAL_SCHEMA = 1        # trial files are sealed; a damaged one is run again
PAPER_PARTS = {"jug": "handle", "cup": "handle", "fourleg": "head", "hammer": "handle"}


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
    threads: int | None = None
    progress: bool = True

    def __post_init__(self):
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
        for filt in (True, False):
            if fused is None:
                res = TaskResult(spec.category, *part_index(spec.category, spec.part), success=False,
                                 cause=NOT_OBSERVED, message=f"fusion failed: {why}")
                clusters_info = []
            else:
                stages = segment_map(fused, sub.poses, segmenter, cfg.stages(filt), scene, "record",
                                     cfg.task.min_cluster_points)
                res = grasp_task(stages, occ, robot, spec.category, spec.part, cfg.task, q_scan=sub.q,
                                 object_categories=obj_cat)
                clusters_info = [{"index": r.index, "points": len(r.cloud), "object_id": r.object_id,
                                  "purity": r.purity, "category": r.category, "scores": r.scores.tolist(),
                                  "views": int(r.views.sum())} for r in stages.clusters]
                if stages.error:
                    res.evaluation["extraction_error"] = stages.error
            res.seconds.update({"fusion": t_fuse, "occupancy": t_occ})
            rec["results"].append(_result_row(res, frac, filt, n, {"clusters": clusters_info,
                                                                   "gt_points": gt_points}))
    rec["seconds"]["total"] = time.perf_counter() - t_trial
    rec["complete"] = True
    return rec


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
                        "r_octree_m": cfg.occupancy.resolution, "max_grasps": cfg.task.max_grasps}
    write_json(out / "summary.json", summary)
    return summary


def _stats(v: list[float]) -> dict:
    if not v:
        return {"mean_s": None, "std_s": None, "n": 0}
    a = np.asarray(v, np.float64)
    return {"mean_s": float(a.mean()), "std_s": float(a.std(ddof=1)) if len(a) > 1 else 0.0, "n": int(len(a))}


def summarize(out: str | Path, indices: list[int] | None = None, key: str | None = None) -> dict:
    """Collect the trial JSONs of ``out`` into the summary (Fig. 11, Fig. 12, Table IV).

    Returns:
        ``{"trials", "levels", "successes": {"filter"|"no_filter": {level: n}}, "successes_by_category":
        {setting: {category: {level: n}}}, "failures": {setting: {level: {cause: n}}}, "times": {phase:
        {mean_s, std_s, n}} (filter-on runs), "times_all": (all runs), "bank_source", "parts"}``.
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
    settings = {"filter": True, "no_filter": False}
    succ = {s: {lv: 0 for lv in levels} for s in settings}
    by_cat: dict = {s: {} for s in settings}
    fail = {s: {lv: {c: 0 for c in CAUSES} for lv in levels} for s in settings}
    times = {p: [] for p in PHASES}
    times_all = {p: [] for p in (*PHASES, "fusion", "occupancy")}
    for r in recs:
        cat = r["spec"]["category"]
        for row in r["results"]:
            s = "filter" if row["filter"] else "no_filter"
            lv = row["level"]
            by_cat[s].setdefault(cat, {x: 0 for x in levels})
            if row["success"]:
                succ[s][lv] += 1
                by_cat[s][cat][lv] += 1
            elif row["cause"] in CAUSES:
                fail[s][lv][row["cause"]] += 1
            for p in times_all:
                v = row["seconds"].get(p)
                if v is not None and math.isfinite(v):
                    times_all[p].append(v)
                    if row["filter"] and p in times:
                        times[p].append(v)
    return {"trials": len(recs), "levels": levels, "successes": succ, "successes_by_category": by_cat,
            "failures": fail, "causes": list(CAUSES), "times": {p: _stats(v) for p, v in times.items()},
            "times_all": {p: _stats(v) for p, v in times_all.items()},
            "bank_source": sorted({r.get("bank_source", "") for r in recs}),
            "parts": {r["spec"]["category"]: r["spec"]["part"] for r in recs},
            "label_names": {c: list(CATEGORIES[c]) for c in CATEGORIES}}
