"""The grasping-trials runner on 2 tiny trials (small camera, 4 scan poses, 32 px bank): per-trial JSON, the
summary's tables (variants, physics column), resume (finished trials are skipped); the physics check of a model
that does not compile is a named failure."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from bishtorch.data.surfels import SurfelCfg
from bishtorch.eval.trials import VARIANTS, TrialsCfg, TrialSpec, _physics_check, run_trials, summarize, trial_specs
from bishtorch.grasp import CandidateCfg
from bishtorch.grasp.physics import COMPILE_FAILED, side_grasp
from bishtorch.perception.occupancy import OccupancyCfg
from bishtorch.pipeline.bank import BankCfg
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.segmenter import SegmenterCfg
from bishtorch.provenance import read_json
from bishtorch.scene.scan_path import ScanPathCfg
from bishtorch.sensor.camera import CameraCfg
from bishtorch.structures import LabeledMesh
from bishtorch.task import CAUSES, PHASES, LookAgainCfg, RefineCfg, TaskCfg


def tiny(out, **kw) -> TrialsCfg:
    return TrialsCfg(out=str(out), categories=("cup", "hammer"), trials_per_category=1, fractions=(0.5, 1.0),
                     camera=CameraCfg.from_fov(80, 60, CameraCfg().fov_x_deg, min_range=0.4, max_range=2.0),
                     scan=ScanPathCfg(poses_per_arc=2, ik_starts=2, ik_iters=60),
                     occupancy=OccupancyCfg(hi=(1.35, 0.5, 0.4), ray_stride=2),
                     segmenter=SegmenterCfg(render=RenderCfg(image_size=32), bank=BankCfg(k_proto=1)),
                     task=TaskCfg(max_grasps=3, candidates=CandidateCfg(num_samples=10)),
                     rd_root=str(out / "no_rd"), bank_surfels=SurfelCfg(method="sample", num_points=300,
                                                                        half_diagonal_m=None, radius_rule="knn"),
                     variants=("filter", "refine"), look_again=LookAgainCfg(max_views=1),
                     refine=RefineCfg(num_grasps=2, iters=5), physics_decompose="hull", progress=False, **kw)


def test_specs_paper_layout():
    specs = trial_specs(TrialsCfg())
    assert len(specs) == 24
    for c in ("jug", "cup", "fourleg", "hammer"):
        mine = [s for s in specs if s.category == c]
        assert len(mine) == 6 and len({s.target for s in mine}) == 6
        assert all(s.distractor.split("_")[0] != c for s in mine)
    assert {s.part for s in specs if s.category == "fourleg"} == {"head"}
    with pytest.raises(ValueError):
        TrialsCfg(parts={"jug": "spout", "cup": "handle", "fourleg": "head", "hammer": "handle"})


def test_two_tiny_trials_and_resume(tmp_path):
    cfg = tiny(tmp_path)
    s = run_trials(cfg)
    assert s["trials"] == 2 and s["ran"] == 2 and s["skipped"] == 0
    assert s["levels"] == ["50", "100"] and "procedural" in s["bank_source"][0]
    files = sorted((tmp_path / "trials").glob("trial_*.json"))
    assert [f.name for f in files] == ["trial_00.json", "trial_01.json"]
    assert s["variants"] == ["filter", "refine"] and set(s["variant_names"]) == set(s["variants"])
    # every (trial, level, variant) run is either a success or one named failure, geometrically and in physics
    for setting in s["variants"]:
        for lv in s["levels"]:
            n_fail = sum(s["failures"][setting][lv][c] for c in CAUSES)
            assert s["successes"][setting][lv] + n_fail == 2
            assert s["physics_successes"][setting][lv] + sum(s["physics_failures"][setting][lv].values()) == 2
    # every planned grasp was simulated; the paper's pipeline never looks again nor refines
    import json
    rows = [row for f in sorted((tmp_path / "trials").glob("trial_*.json")) for row in json.loads(f.read_text())[
        "results"]]
    assert len(rows) == 2 * 2 * 2 and all(("physics" in r) == r["planned"] for r in rows)
    assert all("look_again" in r["evaluation"] for r in rows if r["variant"] == "refine")
    assert not any("look_again" in r["evaluation"] or "refine" in r["evaluation"] for r in rows
                   if r["variant"] != "refine")
    assert set(s["times"]) == set(PHASES) and s["times"]["cluster_extraction"]["n"] == 4
    assert (tmp_path / "summary.json").is_file()
    assert s["setup"] == {"camera": f"{cfg.camera.width} x {cfg.camera.height}",
                          "scan_poses": cfg.scan.poses_per_arc * len(cfg.scan.elevations_deg),
                          "r_octree_m": cfg.occupancy.resolution, "max_grasps": cfg.task.max_grasps,
                          "plan_budget_s": 5.0, "plan_budget_clock": "cpu", "plan_group": 8}
    assert s["trial_seconds"]["n"] == 2 and 0 < s["trial_seconds"]["median_s"] <= s["trial_seconds"]["max_s"]
    assert s["devices"] == [read_json(files[0])["meta"]["device_name"]]
    assert s["load_avg_max"] == max(read_json(f)["meta"]["load_avg"][0] for f in files)
    # resume: nothing is rerun, the files are untouched, the summary is the same
    stamps = [f.stat().st_mtime_ns for f in files]
    s2 = run_trials(cfg)
    assert s2["ran"] == 0 and s2["skipped"] == 2
    assert [f.stat().st_mtime_ns for f in files] == stamps
    assert s2["successes"] == s["successes"] and s2["failures"] == s["failures"]
    # a trial removed is run again; other settings (another key) do not reuse the files
    files[1].unlink()
    assert run_trials(cfg)["ran"] == 1
    assert summarize(tmp_path, key="other")["trials"] == 0


def test_variant_settings():
    cfg = TrialsCfg()
    assert cfg.variants == tuple(VARIANTS)
    paper, added = cfg.task_cfg("filter"), cfg.task_cfg("refine")
    assert paper.plan.sampler == "rrt" and paper.plan.budget_s is None and paper.refine is None
    assert cfg.task_cfg("ompl_budget").plan.sampler == "ompl" and cfg.task_cfg("look_again").refine is None
    assert added.plan.budget_s == cfg.plan_budget_s and added.refine == cfg.refine
    assert (paper.plan.group, added.plan.group, added.plan.budget_clock) == (1, 8, "cpu")
    with pytest.raises(ValueError, match="plan_group must be an integer >= 1"):
        TrialsCfg(plan_group=0)
    with pytest.raises(ValueError, match="unknown variants"):
        TrialsCfg(variants=("filter", "teleport"))


def test_physics_of_a_model_that_does_not_compile_is_named():
    # a flat "object" (all vertices in one plane): no convex hull, MuJoCo refuses the mesh
    v = np.array([[0.9, 0.0, 0.05], [0.95, 0.0, 0.05], [0.9, 0.05, 0.05], [0.95, 0.05, 0.05]])
    f = np.array([[0, 1, 2], [1, 3, 2], [0, 2, 1], [1, 2, 3]])
    mesh = LabeledMesh("cup_flat", "cup", v, f, np.array([1, 1, 1, 1]), ("body", "handle"))
    check = _physics_check(TrialsCfg(physics_decompose="hull"), mesh, SimpleNamespace(pose=np.eye(4)),
                           TrialSpec(0, "cup", "handle", "cup_flat", "jug_0000", 0))
    out = check(torch.from_numpy(side_grasp((0.92, 0.02, 0.05))))
    assert out["cause"] == COMPILE_FAILED and out["success"] is False and out["message"]
    assert TrialsCfg(physics=None) and _physics_check(TrialsCfg(physics=None), mesh, None, None) is None
