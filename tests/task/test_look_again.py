"""Look-again views on the task scene scanned along its first 4 poses: a view is chosen within reach, scanned, fused
and the task rerun; no reachable view is a named failure; a planned task is left alone."""

from dataclasses import replace

import pytest
import torch

from bishtorch.perception.fusion import FusionCfg
from bishtorch.perception.next_view import NextViewCfg
from bishtorch.perception.occupancy import build_occupancy
from bishtorch.perception.stages import fuse_scan
from bishtorch.robot import Robot
from bishtorch.scene.noise import NoiseCfg
from bishtorch.scene.scan import simulate_scan
from bishtorch.scene.scan_path import ScanPath
from bishtorch.task import (
    CAUSES,
    NO_VIEW,
    LookAgainCfg,
    SceneStagesCfg,
    choose_views,
    collision_world,
    grasp_task,
    look_again,
    look_again_reason,
    segment_map,
)
from bishtorch.testing.scenes.task import CAM, OCC_CFG, TASK_CFG, build

FUSION = FusionCfg(voxel_size=0.005, pixel_stride=2)
QUICK = LookAgainCfg(max_views=1, check_unknown=False)


@pytest.fixture(scope="module")
def robot():
    return Robot.load(dtype=torch.float32)


@pytest.fixture(scope="module")
def partial(robot):
    w = build(0, 0)
    sub = w["scan"].prefix(4)
    seg = lambda m, p: segment_map(m, p, w["segmenter"], SceneStagesCfg(fusion=FUSION), w["scene"])  # noqa: E731
    st = seg(fuse_scan(sub, CAM, FUSION), sub.poses)
    occ = build_occupancy(sub.frames.depth, sub.poses, CAM, OCC_CFG)
    res = grasp_task(st, occ, robot, "cup", "handle", TASK_CFG, q_scan=sub.q, object_categories=w["objects"],
                     plan_unobserved=True)
    return {"w": w, "sub": sub, "seg": seg, "stages": st, "occ": occ, "res": res}


def _again(p, robot, la, res=None):
    w = p["w"]

    def capture(q):
        T = robot.frame_pose(q.reshape(1, 6).float(), "camera_optical").double()
        return simulate_scan(w["scene"], ScanPath(q.reshape(1, 6).double(), T, T), CAM, NoiseCfg(), seed=11)

    import copy

    return look_again(copy.deepcopy(p["res"] if res is None else res), p["stages"], p["sub"], p["occ"], robot, "cup",
                      "handle", TASK_CFG, la, cam=CAM, capture=capture, fuse=lambda s: fuse_scan(s, CAM, FUSION),
                      segment=p["seg"], q_moves=p["sub"].q, object_categories=w["objects"])


def test_partial_scan_fails_and_asks_to_look_again(partial):
    r = partial["res"]
    assert not r.planned and r.num_candidates > 0 and r.plan_status      # the wrist cannot reach behind the mug
    assert look_again_reason(r) == "grasps blocked"


def test_views_within_reach(partial, robot):
    p = partial
    world = collision_world(p["occ"], robot, None, p["sub"].q, TASK_CFG, p["stages"].segmentation.plane,
                            p["stages"].surfels.points)
    pts = p["stages"].segmentation.clusters[p["res"].target_cluster].cloud.points
    ch = choose_views(p["occ"], world, p["sub"].q[-1], pts.amin(0) - 0.1, pts.amax(0) + 0.1, CAM, QUICK)
    assert ch.candidates == 96 and ch.targets > 0 and ch.q.shape[0] >= 1
    assert (ch.scores[:-1] >= ch.scores[1:]).all() and float(ch.scores[-1]) >= QUICK.min_score
    assert bool(robot.within_limits(ch.q, tol=1e-6).all()) and not bool(world.in_collision(ch.q).any())
    # the camera looks at the region's centre from where IK put it
    centre = ((pts.amin(0) + pts.amax(0)) / 2).double()
    to_c = torch.nn.functional.normalize(centre - ch.poses[:, :3, 3].double(), dim=-1)
    assert bool(((ch.poses[:, :3, 2].double() * to_c).sum(-1) > 0.999).all())


def test_one_view_scanned_fused_and_retried(partial, robot):
    r = _again(partial, robot, QUICK)
    log = r.evaluation["look_again"]
    assert log["reason_first"] == "grasps blocked" and len(log["views"]) == 1
    v = log["views"][0]
    assert v["score"] >= QUICK.min_score and v["reachable"] >= 1 and {"scan_s", "segment_s"} <= set(v)
    assert r.evaluation["frames"] == 5                                      # the 4 scan frames + the new view
    assert r.cause in CAUSES or r.success
    assert r.seconds["look_again"] > 0
    if r.planned:                                   # the trajectory starts at the view, not at the scan's end
        assert not torch.allclose(r.trajectory[0].double(), partial["sub"].q[-1].double(), atol=1e-3)


def test_no_reachable_view_is_a_named_failure(partial, robot):
    far = replace(QUICK, views=NextViewCfg(radii=(1.8,)))        # in the camera's range, out of the arm's reach
    r = _again(partial, robot, far)
    assert r.cause == NO_VIEW and r.success is False and not r.planned and r.trajectory is None
    v = r.evaluation["look_again"]["views"][0]
    assert v["best_score"] >= QUICK.min_score and v["reachable"] == 0
    assert r.evaluation["look_again"]["stopped"] == NO_VIEW and r.evaluation["frames"] == 4
    assert r.evaluation["look_again"]["cause_before"] == partial["res"].cause
    assert NO_VIEW in r.message
    # nothing worth seeing (no candidate scores enough): the same named failure, before any IK
    r = _again(partial, robot, replace(QUICK, min_score=1e9))
    assert r.cause == NO_VIEW and r.evaluation["look_again"]["views"][0]["reachable"] == 0


def test_planned_task_is_left_alone(partial, robot):
    w = partial["w"]
    st = w["stages"]
    ok = grasp_task(st, w["occ"], robot, "cup", "handle", TASK_CFG, q_scan=w["scan"].q, object_categories=w["objects"])
    assert ok.planned and ok.success
    r = _again(partial, robot, QUICK, res=ok)
    again = r.evaluation["look_again"]
    assert r.success and again["views"] == [] and again["stopped"] == "planned"
    torch.testing.assert_close(r.grasp, ok.grasp)


def test_region_of_interest_is_the_target_clusters_box():
    from types import SimpleNamespace as NS

    from bishtorch.task import TaskResult
    from bishtorch.task.look_again import region_of_interest

    a, b = torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.1, 0.1]]), torch.tensor([[1.0, 1.0, 0.0], [1.2, 1.1, 0.3]])
    # cluster 0 was skipped (too small for BiSH-PA): the target index still names the segmentation's cluster 1
    stages = NS(segmentation=NS(clusters=[NS(cloud=NS(points=a)), NS(cloud=NS(points=b))]), clusters=[NS()])
    res = TaskResult("cup", 1, "handle", target_cluster=1)
    lo, hi = region_of_interest(stages, res, 0.05)
    torch.testing.assert_close(lo, torch.tensor([0.95, 0.95, -0.05]))
    torch.testing.assert_close(hi, torch.tensor([1.25, 1.15, 0.35]))
    lo, hi = region_of_interest(stages, TaskResult("cup", 1, "handle"), 0.0)         # no target: every cluster
    torch.testing.assert_close(lo, torch.zeros(3))
    torch.testing.assert_close(hi, torch.tensor([1.2, 1.1, 0.3]))
    assert region_of_interest(NS(segmentation=None), res, 0.1) is None


def test_blocking_unknown_is_what_the_arm_runs_through(robot):
    """The unknown voxels a trajectory's spheres overlap, against a brute-force check of every voxel; an unknown
    box off the path gives none."""
    from bishtorch.perception.occupancy import UNKNOWN
    from bishtorch.plan.validate import densify
    from bishtorch.task.look_again import blocking_unknown
    from bishtorch.testing.scenes.plan import Q_SCAN_END, box_grid, model_for

    q0 = torch.as_tensor(Q_SCAN_END, dtype=torch.float32)
    q1 = q0 + torch.tensor([0.2, 0.4, 0.3, 0.0, 0.2, 0.0])
    traj = torch.stack([q0, q1])
    on = robot.frame_pose(((q0 + q1) / 2)[None], "grasp_frame")[0, :3, 3].double()  # the hand mid-way
    box = (tuple((on - 0.05).tolist()), tuple((on + 0.05).tolist()))
    off = ((1.2, -0.6, 0.05), (1.3, -0.5, 0.15))
    grid = box_grid(unknown=[box, off])
    model = model_for(robot, box_grid())
    got = blocking_unknown(grid, model, traj, 10**6, 0.02)
    # brute force: every unknown voxel against every sphere of every densified configuration
    q = densify(traj, 0.02)
    c, r = model.sphere_centers(q).reshape(-1, 3).double(), (model.radii + model.voxel_radius).double().repeat(len(q))
    unk = grid.centers()[grid.states() == UNKNOWN]
    want = unk[torch.tensor([bool(((c - u).norm(dim=1) <= r).any()) for u in unk])]
    assert got.shape[0] > 0 and torch.equal(got, want)
    lo, hi = torch.tensor(box[0]) - 0.03, torch.tensor(box[1]) + 0.03
    assert bool(((got >= lo) & (got <= hi)).all(1).all())                     # from the box on the path only
    assert blocking_unknown(grid, model, traj, 5, 0.02).shape[0] == 5          # at most max_targets
    assert blocking_unknown(box_grid(unknown=[off]), model, traj, 10**6, 0.02).shape[0] == 0


def test_views_scored_on_the_blockers(partial, robot):
    """Blocked only by unknown space: the views are scored on the unknown voxels the optimistic plan's arm runs
    through (``target_blockers``), or, without it, on those around the target."""
    r = _again(partial, robot, replace(QUICK, check_unknown=True))
    v = r.evaluation["look_again"]["views"][0]
    assert v["reason"] == "grasps blocked" and v["blockers"] > 0 and v["targets"] == v["blockers"]
    r = _again(partial, robot, replace(QUICK, check_unknown=True, target_blockers=False))
    v2 = r.evaluation["look_again"]["views"][0]
    assert "blockers" not in v2 and v2["targets"] > 0
