"""grasp_task on a small simulated scene: a mug-handle task that succeeds (checked against the ground truth) and
each named failure on bad input (a planning budget spent included); plus the target rule, the sphere clearing, the
collision world and the grasp refinement."""

import math
from dataclasses import replace

import pytest
import torch

from bishtorch.grasp import HandCfg
from bishtorch.grasp.quality import closing_region
from bishtorch.perception.clusters import Segmentation
from bishtorch.perception.occupancy import OccupancyGrid
from bishtorch.plan.collision import obstacle_mask
from bishtorch.plan.trajopt import BUDGET_EXHAUSTED
from bishtorch.robot import Robot
from bishtorch.sensor.frames import SurfelMap
from bishtorch.task import (
    CLASSIFICATION,
    GRASP_PLANNING,
    MOTION_PLANNING,
    NOT_OBSERVED,
    SEGMENTATION,
    RefineCfg,
    TaskError,
    choose_target,
    clear_spheres,
    collision_world,
    grasp_task,
    refine_grasps,
)
from bishtorch.testing.scenes.task import TASK_CFG, build, mug_handle


@pytest.fixture(scope="module")
def world():
    return build(0, 0)


@pytest.fixture(scope="module")
def robot():
    return Robot.load(dtype=torch.float32)


def _run(w, robot, category="cup", part="handle", cfg=TASK_CFG, clusters=None, surfels=None, seg=None, occ="grid",
         gt=True):
    st = w["stages"]
    return grasp_task((w["fused"] if surfels is None else surfels, st.segmentation if seg is None else seg,
                       st.clusters if clusters is None else clusters), w["occ"] if occ == "grid" else occ, robot,
                      category, part, cfg, q_scan=w["scan"].q, object_categories=w["objects"] if gt else None,
                      seconds=st.phase_seconds())


def test_mug_handle_succeeds(world, robot):
    r = _run(world, robot)
    assert r.planned and r.success and r.cause is None, r.message
    assert r.part == 1 and r.part_name == "handle"
    # the chosen cluster is the mug (ground truth), the grasp a proper pose, the trajectory starts at the scan end
    assert world["objects"][r.evaluation["target_object_id"]] == "cup"
    assert r.grasp.shape == (4, 4) and r.grasp_frame.shape == (4, 4)
    torch.testing.assert_close(r.grasp[:3, :3] @ r.grasp[:3, :3].T, torch.eye(3, dtype=r.grasp.dtype), atol=1e-4,
                               rtol=0)
    assert r.trajectory.shape[1] == 6 and 0 < r.approach_start < r.trajectory.shape[0]
    torch.testing.assert_close(r.trajectory[0].double(), world["scan"].q[-1].double(), atol=1e-5, rtol=0)
    # the robot's grasp frame at the last waypoint is the planned grasp pose
    T = robot.frame_pose(r.trajectory[-1:].float(), "grasp_frame")[0].double()
    torch.testing.assert_close(T, r.grasp_frame, atol=2e-3, rtol=0)
    # success = ground-truth handle points of a cup inside the closing region
    fused = world["fused"]
    _, pi, _ = closing_region(r.grasp[None].float(), fused.points, TASK_CFG.hand)
    good = (fused.part_label[pi] == 1) & (fused.object_id[pi] == r.evaluation["target_object_id"])
    assert int(good.sum()) == r.evaluation["closing_part_points"] > 0
    assert set(r.seconds) >= {"cluster_extraction", "filter", "classification_segmentation", "grasp_planning",
                              "motion_planning"}
    assert all(v >= 0 for v in r.seconds.values())
    # without ground truth: planned, not scored
    r2 = _run(world, robot, gt=False)
    assert r2.planned and r2.success is None and r2.cause is None and r2.evaluation.get("closing_points") is None
    d = r.to_dict()
    assert d["success"] is True and len(d["trajectory"]) == r.trajectory.shape[0]


def test_no_cluster_of_the_category(world, robot):
    # no jug in the scene: not observed (ground truth); without ground truth the pipeline only knows that no
    # cluster was categorized as a jug
    r = _run(world, robot, category="jug")
    assert not r.planned and r.success is False and r.cause == NOT_OBSERVED
    assert _run(world, robot, category="jug", gt=False).cause == CLASSIFICATION
    # the mug is observed but no cluster is categorized as a cup: classification
    st = world["stages"]
    relabelled = [replace(c, category="hammer") for c in st.clusters]
    assert _run(world, robot, clusters=relabelled).cause == CLASSIFICATION
    # no cluster at all / no segmentation
    assert _run(world, robot, clusters=[]).cause == NOT_OBSERVED
    empty = Segmentation(st.segmentation.plane, st.segmentation.plane_inliers, st.segmentation.above,
                         st.segmentation.cluster_of, [])
    assert _run(world, robot, seg=empty).cause == NOT_OBSERVED


def test_no_point_of_the_part(world, robot):
    st = world["stages"]
    body_only = [replace(c, labels=torch.zeros_like(c.labels)) if c.category == "cup" else c for c in st.clusters]
    r = _run(world, robot, clusters=body_only)
    assert r.cause == SEGMENTATION and "no point" in r.message and r.num_candidates == 0


def test_unreachable_object_far_away(world, robot):
    # the whole map moved 3 m away from the robot: candidates exist, no IK solution reaches them
    f = world["fused"]
    shift = torch.tensor([3.0, 0.0, 0.0])
    far = SurfelMap(f.points + shift, f.normals, f.radii, f.object_id, f.part_label)
    st = world["stages"]
    seg = st.segmentation
    moved = [replace(c, cloud=replace(c.cloud, points=c.cloud.points + shift)) for c in seg.clusters]
    seg_far = Segmentation(seg.plane, seg.plane_inliers, seg.above, seg.cluster_of, moved)
    r = _run(world, robot, surfels=far, seg=seg_far)
    assert r.num_candidates > 0 and not r.planned
    assert r.cause == MOTION_PLANNING and r.plan_status == "unreachable"


def test_no_collision_free_candidate(world, robot):
    # a hand whose fingers are 1 mm apart fits around nothing: no grasp candidate
    tiny = replace(TASK_CFG, hand=HandCfg(finger_width=0.01, hand_outer_diameter=0.021))
    r = _run(world, robot, cfg=tiny)
    assert r.cause == GRASP_PLANNING and r.num_candidates == 0
    # a world that was never observed (all unknown = obstacles): candidates, but no collision-free trajectory
    blind = OccupancyGrid(world["occ"].cfg)
    r = _run(world, robot, occ=blind)
    assert r.num_candidates > 0 and r.cause == MOTION_PLANNING and not r.planned
    # no grid at all
    assert _run(world, robot, occ=None).cause == MOTION_PLANNING


def test_bad_request(world, robot):
    with pytest.raises(TaskError, match="no part"):
        _run(world, robot, part="spout")
    with pytest.raises(TaskError, match="unknown category"):
        _run(world, robot, category="teapot")


def test_choose_target_rule(world):
    st = world["stages"]
    c0 = st.clusters[0]
    a = replace(c0, index=5, category="cup", scores=torch.tensor([10.0, 20.0]))      # ratio 0.5
    b = replace(c0, index=6, category="cup", scores=torch.tensor([4.0, 5.0]))        # ratio 0.8 (smaller score)
    h = replace(c0, index=7, category="hammer", scores=torch.tensor([9.0, 1.0]))
    assert choose_target([b, a, h], "cup").index == 5
    assert choose_target([h], "cup") is None and choose_target([b, h], "hammer").index == 7


def test_clear_spheres_superset_of_exact():
    g = torch.ones(20, 20, 20, dtype=torch.bool)
    lo, res = (0.0, 0.0, 0.0), 0.02
    c = torch.tensor([[0.2, 0.2, 0.2], [0.05, 0.38, 0.1], [-0.03, 0.2, 0.2]], dtype=torch.float64)
    r = torch.tensor([0.05, 0.1, 0.06], dtype=torch.float64)
    out = clear_spheres(g, lo, res, c, r)
    ax = (torch.arange(20, dtype=torch.float64) + 0.5) * res
    cen = torch.stack(torch.meshgrid(ax, ax, ax, indexing="ij"), -1)
    d = (cen[..., None, :] - c).norm(dim=-1)                                       # [20, 20, 20, 3]
    inside = (d < r).any(-1)
    assert bool(inside.any()) and not bool(out[inside].any())                      # every exact voxel cleared
    slack = (d < r + math.sqrt(3) * res + 0.01).any(-1)
    assert bool(out[~slack].all())                                                 # nothing far is cleared


def test_collision_world_start_free(world, robot):
    st = world["stages"]
    cl = st.segmentation.clusters[choose_target(st.clusters, "cup").index]
    q = world["scan"].q
    model = collision_world(world["occ"], robot, cl.cloud.points, q, TASK_CFG, st.segmentation.plane,
                            world["fused"].points)
    assert not bool(model.in_collision(q.float()).any())
    # in a never-observed grid (all obstacles) the robot's swept volume along the scan is cleared: the scan
    # configurations are free, and fewer obstacles remain than without the clearing
    blind = OccupancyGrid(world["occ"].cfg)
    swept = collision_world(blind, robot, None, q, TASK_CFG)
    unswept = collision_world(blind, robot, None, None, replace(TASK_CFG, clear_robot=False))
    assert not bool(swept.in_collision(q.float()).any())
    assert int((swept.field.dist == 0).sum()) < int((unswept.field.dist == 0).sum()) == blind.logodds.numel()
    # the target's voxels are cleared; the fitted plane replaces the table layer (voxel centres within one voxel
    # of it): most of the layer's obstacles leave the field; the model's plane is the fitted one, bounded by the
    # grid's x-y extent
    obst = obstacle_mask(world["occ"])
    assert int(obst.sum()) > int((model.field.dist == 0).sum())
    pl = st.segmentation.plane.double()
    layer = (world["occ"].centers().double() @ pl[:3] + pl[3]).abs() < world["occ"].cfg.resolution
    assert float(obst[layer].float().mean()) > 0.9 > 0.2 > float((model.field.dist[layer] == 0).float().mean())
    torch.testing.assert_close(model.plane.double(), pl / pl[:3].norm(), atol=1e-6, rtol=0)
    torch.testing.assert_close(model.plane_xy[0].double(), torch.tensor(world["occ"].cfg.lo[:2]).double())


def test_planning_budget_spent_is_a_named_failure(world, robot):
    # a budget spent before the first grasp is planned: no trajectory, the planner's status says why
    spent = replace(TASK_CFG, plan=replace(TASK_CFG.plan, budget_s=1e-6))
    r = _run(world, robot, cfg=spent)
    assert r.cause == MOTION_PLANNING and not r.planned and r.trajectory is None
    assert r.plan_status == BUDGET_EXHAUSTED and BUDGET_EXHAUSTED in r.message


def test_refinement_moves_grasps_back_onto_the_part(world, robot):
    st, f = world["stages"], world["fused"]
    mug = mug_handle(world)
    cl, rows, gp = mug["cluster"], mug["rows"], mug["plan"]
    model = collision_world(world["occ"], robot, cl.cloud.points, world["scan"].q, TASK_CFG, st.segmentation.plane,
                            f.points)
    good = gp.grasps.poses[:4].double()
    off = good.clone()
    off[:, :3, 3] -= 0.02 * off[:, :3, 0]                  # 2 cm back along the approach: few part points inside
    part = f.points[rows].double()
    count = lambda T: torch.bincount(closing_region(T, part, TASK_CFG.hand)[0], minlength=4)  # noqa: E731
    r = refine_grasps(off, f.points[rows], f.points, model, world["scan"].q[-1], TASK_CFG.hand,
                      TASK_CFG.plan.approach_distance, RefineCfg(num_grasps=4))
    assert r.poses.shape == (4, 4, 4) and r.poses.dtype == torch.float64
    assert bool((r.cost < r.start_cost).all()) and bool(torch.isfinite(r.cost).all())
    assert int(count(r.poses).sum()) > int(count(off).sum()) + 40
    # rigid motions, inside the trust region's reach
    torch.testing.assert_close(r.poses[:, :3, :3] @ r.poses[:, :3, :3].transpose(1, 2),
                               torch.eye(3, dtype=torch.float64).expand(4, 3, 3), atol=1e-5, rtol=0)
    assert float((r.poses[:, :3, 3] - off[:, :3, 3]).norm(dim=1).max()) < 0.06


def test_refinement_in_the_task_never_returns_a_colliding_plan(world, robot):
    # a world never observed (all unknown): every candidate and every refined one fails, by name
    blind = OccupancyGrid(world["occ"].cfg)
    cfg = replace(TASK_CFG, refine=RefineCfg(num_grasps=2, iters=5))
    r = _run(world, robot, cfg=cfg, occ=blind)
    assert r.cause == MOTION_PLANNING and not r.planned and r.trajectory is None
    info = r.evaluation["refine"]
    assert info["refined"] == 4 and 0 <= info["kept"] <= 4 and r.seconds["refinement"] > 0
    assert not r.evaluation.get("refined")
