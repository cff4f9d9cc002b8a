"""Reaching a grasp: straight line, trajectory optimisation around a box, named failures, never a colliding path,
RRT-Connect fallback, dense (swept) validation."""

import math

import torch

from bishtorch.plan.ik import IKCfg, solve_ik
from bishtorch.plan.rrt import RRTCfg, rrt_connect
from bishtorch.plan.trajopt import (
    APPROACH_BLOCKED,
    GOAL_IN_COLLISION,
    NO_PATH,
    START_INVALID,
    SUCCESS,
    UNREACHABLE,
    PlanCfg,
    TrajOptCfg,
    approach_poses,
    optimize_trajectories,
    plan_grasp,
)
from bishtorch.plan.validate import densify, path_valid, validate_paths
from bishtorch.robot.kinematics import pose_error
from bishtorch.testing.scenes.plan import Q_SCAN_END, box_grid, down_pose, model_for

GOAL = (0.95, -0.2, 0.12)
FINE = math.radians(0.25)


def _assert_collision_free(model, q):
    """Independent of the planner's own check: 4x finer resolution, every point and segment."""
    dense = densify(q, FINE)
    assert not bool(model.in_collision(dense).any())
    assert not bool(model.segment_in_collision(dense).any())
    assert bool(model.robot.within_limits(dense, tol=1e-5).all())


def _pre_grasp_solution(robot, q0, goal=GOAL):
    pre = approach_poses(down_pose(goal).float()[None], PlanCfg().approach_distance, 1)[:, 0]
    return solve_ik(robot, pre, IKCfg(), q_ref=q0).best[0]


class TestDensify:
    def test_smoke(self):
        path = torch.tensor([[0.0] * 6, [0.1, -0.2, 0.0, 0.0, 0.0, 0.05], [0.1, -0.2, 0.3, 0.0, 0.0, 0.05]])
        d = densify(path, math.radians(1.0))
        assert torch.equal(d[0], path[0]) and torch.equal(d[-1], path[-1])
        assert float((d[1:] - d[:-1]).abs().max()) <= math.radians(1.0) + 1e-7
        assert d.shape[0] == 1 + math.ceil(0.2 / math.radians(1.0)) + math.ceil(0.3 / math.radians(1.0))
        assert bool((path[1] == d).all(-1).any())  # waypoints kept


class TestPlanGrasp:
    def test_straight_line_in_free_space(self, robot, q0):
        model = model_for(robot, box_grid())
        res = plan_grasp(model, q0, down_pose(GOAL).float())
        assert res.success and res.method == "straight" and res.grasp_index == 0
        assert torch.equal(res.q[0], q0)
        _assert_collision_free(model, res.q)
        # ends at the grasp; the approach moves grasp_frame along a straight line
        T = robot.frame_pose(res.q[res.approach_start:], "grasp_frame")
        err = pose_error(T[-1:], down_pose(GOAL).float()[None])
        assert float(err[0, :3].norm()) < 1e-4 and float(err[0, 3:].norm()) < 1e-3
        p = T[:, :3, 3].double()
        line = p[-1] - p[0]
        off = torch.linalg.cross(p - p[0], line.expand_as(p)).norm(dim=1) / line.norm()
        assert float(off.max()) < 1e-3 and abs(float(line.norm()) - 0.10) < 1e-3

    def test_around_box_obstacle(self, robot, q0, wall_model):
        q_pre = _pre_grasp_solution(robot, q0)
        assert not path_valid(wall_model, torch.stack([q0, q_pre]))  # the box blocks the straight line
        res = plan_grasp(wall_model, q0, down_pose(GOAL).float())
        assert res.status == SUCCESS and res.method in ("trajopt", "ompl", "rrt_connect")
        _assert_collision_free(wall_model, res.q)

    def test_optimiser_bends_a_blocked_line(self, robot, q0, wall_model):
        q_pre = _pre_grasp_solution(robot, q0)
        path, stats = optimize_trajectories(wall_model, q0, q_pre[None], TrajOptCfg(num_seeds=1, noise=0.0))
        assert path is not None and stats["iters"] > 0  # the only seed was the blocked line: Adam moved it
        assert torch.equal(path[0], q0) and torch.equal(path[-1], q_pre)
        _assert_collision_free(wall_model, path)

    def test_goal_inside_obstacle(self, robot, q0):
        model = model_for(robot, box_grid([((0.85, -0.3, 0.0), (1.05, -0.1, 0.3))]))
        res = plan_grasp(model, q0, down_pose(GOAL).float())
        assert res.status == GOAL_IN_COLLISION and not res.success and res.q is None

    def test_unreachable(self, robot, q0):
        res = plan_grasp(model_for(robot, box_grid()), q0, down_pose((2.7, 0.0, 0.3)).float())
        assert res.status == UNREACHABLE and res.q is None

    def test_start_in_collision(self, robot):
        model = model_for(robot, box_grid([((0.55, 0.2, 0.3), (0.95, 0.5, 0.5))]))
        res = plan_grasp(model, torch.tensor(Q_SCAN_END), down_pose(GOAL).float())
        assert res.status == START_INVALID and res.q is None

    def test_first_plannable_grasp_is_used(self, robot, q0):
        model = model_for(robot, box_grid([((0.85, -0.3, 0.0), (1.05, -0.1, 0.3))]))
        grasps = torch.stack([down_pose(GOAL), down_pose((2.7, 0.0, 0.3)), down_pose((0.95, 0.2, 0.12))]).float()
        res = plan_grasp(model, q0, grasps)
        assert res.success and res.grasp_index == 2
        _assert_collision_free(model, res.q)

    def test_never_returns_a_colliding_path(self, robot, q0):
        g = torch.Generator().manual_seed(0)
        cfg = PlanCfg(ik=IKCfg(num_seeds=8), trajopt=TrajOptCfg(iters=40), rrt=RRTCfg(max_iters=150))
        outcomes = []
        for _ in range(6):  # six scenes of five random boxes, random goals
            boxes = []
            for _ in range(5):
                c = torch.tensor([0.6, -0.45, 0.0]) + torch.rand(3, generator=g) * torch.tensor([0.7, 0.9, 0.35])
                h = 0.03 + 0.15 * torch.rand(3, generator=g)
                boxes.append((tuple((c - h).tolist()), tuple((c + h).tolist())))
            model = model_for(robot, box_grid(boxes))
            goal = (0.8 + 0.3 * float(torch.rand(1, generator=g)), -0.3 + 0.6 * float(torch.rand(1, generator=g)), 0.12)
            res = plan_grasp(model, q0, down_pose(goal).float(), cfg)
            outcomes.append((res.status, res.method))
            assert res.status in (SUCCESS, START_INVALID, UNREACHABLE, GOAL_IN_COLLISION, APPROACH_BLOCKED, NO_PATH)
            if res.success:
                _assert_collision_free(model, res.q)
            else:
                assert res.q is None and res.method == ""
        assert (SUCCESS, "straight") in outcomes and (SUCCESS, "trajopt") in outcomes  # not all trivial
        assert any(s != SUCCESS for s, _ in outcomes)


class TestRRTConnect:
    def test_finds_path_in_simple_scene(self, robot, q0, wall_model):
        q_pre = _pre_grasp_solution(robot, q0)
        path = rrt_connect(wall_model, q0, q_pre, RRTCfg(seed=1))
        assert path is not None and path.shape[1] == 6
        assert torch.equal(path[0], q0) and torch.allclose(path[-1], q_pre)
        _assert_collision_free(wall_model, path)
        again = rrt_connect(wall_model, q0, q_pre, RRTCfg(seed=1))
        assert torch.equal(path, again)  # seeded

    def test_goal_in_collision(self, robot, q0):
        model = model_for(robot, box_grid([((0.85, -0.3, 0.0), (1.05, -0.1, 0.3))]))
        q_goal = solve_ik(robot, down_pose(GOAL).float(), IKCfg(), q_ref=q0).best[0]
        assert bool(model.in_collision(q_goal[None])[0])
        assert rrt_connect(model, q0, q_goal, RRTCfg(max_iters=20)) is None


class TestValidate:
    def test_swept_check_catches_a_jump_through_an_obstacle(self, robot, q0, wall_model):
        q_pre = _pre_grasp_solution(robot, q0)
        line = torch.stack([q0, q_pre])
        assert not bool(wall_model.in_collision(line).any())  # both ends are free ...
        assert bool(wall_model.segment_in_collision(line)[0])  # ... but the segment between them is not
        assert bool(wall_model.in_collision(densify(line, FINE)).any())
        assert validate_paths(wall_model, [line, line[:1]]).tolist() == [False, True]
