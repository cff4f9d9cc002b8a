"""OMPL's RRT-Connect as the sampling fallback: a path around a wall, several goals, the dense check has the last
word, seeded reproducibility (per process), named failures; the planning budget of :func:`plan_grasp`."""

import json
import os
import subprocess
import sys
import time
from dataclasses import replace

import pytest
import torch

from bishtorch.paths import REPO_ROOT
from bishtorch.plan import sampling
from bishtorch.plan.budget import Deadline, clock
from bishtorch.plan.ik import IKCfg, solve_ik
from bishtorch.plan.sampling import OMPLCfg, ompl_connect
from bishtorch.plan.trajopt import BUDGET_EXHAUSTED, NO_PATH, SUCCESS, PlanCfg, TrajOptCfg, plan_grasp
from bishtorch.plan.validate import path_valid
from bishtorch.robot.kinematics import Robot
from bishtorch.testing.scenes.plan import Q_SCAN_END, WALL, box_grid, down_pose, model_for
from tests.plan.test_trajopt import GOAL, _assert_collision_free, _pre_grasp_solution

pytest.importorskip("ompl")

# one straight seed, checked once: the wall sends the plan to the sampler
NO_TRAJOPT = TrajOptCfg(iters=0, num_seeds=1, noise=0.0)


class TestOMPLConnect:
    def test_finds_path_around_wall(self, robot, q0, wall_model):
        q_pre = _pre_grasp_solution(robot, q0)
        assert not path_valid(wall_model, torch.stack([q0, q_pre]))  # the straight line collides
        path, stats = ompl_connect(wall_model, q0, q_pre[None])
        assert path is not None and path.shape[1] == 6 and path.dtype == q0.dtype
        assert stats["status"] == "Exact solution" and stats["motions"] > 0
        assert torch.equal(path[0], q0) and torch.equal(path[-1], q_pre)
        assert path_valid(wall_model, path)
        _assert_collision_free(wall_model, path)

    def test_several_goals_invalid_ones_dropped(self, robot, q0, wall_model):
        q_pre = _pre_grasp_solution(robot, q0)
        blocked = solve_ik(robot, down_pose((0.95, 0.05, 0.2)).float(), IKCfg(), q_ref=q0).best[0]  # hand in the wall
        assert bool(wall_model.in_collision(blocked[None])[0])
        path, _ = ompl_connect(wall_model, q0, torch.stack([blocked, q_pre]))
        assert path is not None and torch.equal(path[-1], q_pre)
        _assert_collision_free(wall_model, path)

    def test_invalid_goal_is_no_path(self, robot, q0):
        model = model_for(robot, box_grid([((0.85, -0.3, 0.0), (1.05, -0.1, 0.3))]))
        q_goal = solve_ik(robot, down_pose(GOAL).float(), IKCfg(), q_ref=q0).best[0]
        path, stats = ompl_connect(model, q0, q_goal)
        assert path is None and stats["status"] == "invalid goals"

    def test_no_time_is_no_path(self, robot, q0, wall_model):
        q_pre = _pre_grasp_solution(robot, q0)
        path, stats = ompl_connect(wall_model, q0, q_pre[None], OMPLCfg(time_limit=1e-4))
        assert path is None and stats["status"] != "Exact solution"

    def test_path_failing_the_dense_check_is_not_returned(self, robot, q0, wall_model, monkeypatch):
        q_pre = _pre_grasp_solution(robot, q0)
        monkeypatch.setattr(sampling, "path_valid", lambda *a, **k: False)
        path, stats = ompl_connect(wall_model, q0, q_pre[None])
        assert path is None and stats["status"] == "rejected by the dense check"

    def test_seeded_in_a_fresh_process(self):
        """OMPL's seed is process-wide (module docstring): the same call in two fresh processes, same path."""
        code = ("import json, torch; from tests.plan.test_sampling import _fresh_process_path; "
                "print(json.dumps(_fresh_process_path()))")
        env = {**os.environ, "PYTHONPATH": str(REPO_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        outs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO_ROOT,
                               timeout=300) for _ in range(2)]
        paths = [json.loads(o.stdout.strip().splitlines()[-1]) for o in outs]
        assert paths[0] is not None and paths[0] == paths[1]


def _fresh_process_path():
    """The wall-scene OMPL path of a fresh process (seed 7), as a list."""
    torch.set_num_threads(1)
    robot = Robot.load(dtype=torch.float32)
    q0 = torch.tensor(Q_SCAN_END)
    q_pre = _pre_grasp_solution(robot, q0)
    path, _ = ompl_connect(model_for(robot, box_grid([WALL])), q0, q_pre[None], OMPLCfg(seed=7, simplify=False))
    return None if path is None else path.tolist()


class TestPlanGraspSampler:
    @pytest.mark.parametrize("sampler, method", [("ompl", "ompl"), ("rrt", "rrt_connect")])
    def test_fallback_after_trajopt(self, q0, wall_model, sampler, method):
        res = plan_grasp(wall_model, q0, down_pose(GOAL).float(), PlanCfg(trajopt=NO_TRAJOPT, sampler=sampler))
        assert res.status == SUCCESS and res.method == method
        _assert_collision_free(wall_model, res.q)

    def test_no_path_is_named(self, q0, wall_model):
        cfg = PlanCfg(trajopt=NO_TRAJOPT, ompl=OMPLCfg(time_limit=1e-4))
        res = plan_grasp(wall_model, q0, down_pose(GOAL).float(), cfg)
        assert res.status == NO_PATH and res.q is None and res.method == ""

    def test_no_sampler(self, q0, wall_model):
        res = plan_grasp(wall_model, q0, down_pose(GOAL).float(), PlanCfg(trajopt=NO_TRAJOPT, sampler=None))
        assert res.status == NO_PATH and res.q is None

    def test_bad_settings(self):
        with pytest.raises(ValueError):
            PlanCfg(sampler="prm")
        with pytest.raises(ValueError, match="budget clock must be 'wall' or 'cpu', not 'gpu'"):
            PlanCfg(budget_s=1.0, budget_clock="gpu")
        with pytest.raises(ValueError):
            PlanCfg(budget_s=0.0)


def test_deadline_clocks():
    """The CPU clock does not run while the process waits (other jobs' time is not this planner's)."""
    wall, cpu = Deadline.after(0.1, "wall"), Deadline.after(0.1, "cpu")
    time.sleep(0.3)
    assert wall.passed() and wall.left() < 0
    assert not cpu.passed() and 0 < cpu.left() <= 0.1
    assert Deadline.after(None) is None


class TestBudget:
    # one straight (blocked) seed, validated at iteration 0 and then only at its (huge) last: only the budget stops it
    ENDLESS = TrajOptCfg(iters=10**7, check_every=10**7, num_seeds=1, noise=0.0)

    @pytest.mark.parametrize("kind", ["wall", "cpu"])
    def test_budget_stops_the_optimiser(self, q0, wall_model, kind):
        grasps = torch.stack([down_pose(GOAL), down_pose((0.95, -0.15, 0.12))]).float()
        now = clock(kind)
        t0 = now()
        res = plan_grasp(wall_model, q0, grasps, PlanCfg(trajopt=self.ENDLESS, budget_s=0.5, budget_clock=kind))
        wall_s = now() - t0          # on the budget's own clock
        assert res.status == BUDGET_EXHAUSTED and res.q is None and not res.success
        assert res.num_tried == 1  # the second grasp was not started
        assert res.seconds["trajopt_0"]["budget_exhausted"] and res.seconds["budget_s"] == 0.5
        # what the budget cannot cut: the batched IK up front, one grasp's approach and one optimiser step
        assert wall_s < 0.5 + res.seconds["ik"] + res.seconds["approach_0"] + 2.0

    @pytest.mark.parametrize("kind", ["wall", "cpu"])
    def test_budget_cuts_the_sampler(self, q0, wall_model, monkeypatch, kind):
        """With every edge rejected OMPL could search for its whole 30 s: the budget stops it at ~1 s (on the CPU
        clock through a termination condition OMPL polls)."""
        real = sampling._motion_validator

        def reject_all(ob, si, model, check_step, counts):
            class Never(ob.MotionValidator):
                def checkMotion(self, s1, s2, *last_valid) -> bool:  # noqa: N802
                    counts["motions"] += 1
                    return False

            return Never(si) if real is not None else None

        monkeypatch.setattr(sampling, "_motion_validator", reject_all)
        cfg = PlanCfg(trajopt=NO_TRAJOPT, budget_s=1.0, ompl=OMPLCfg(time_limit=30.0), budget_clock=kind)
        now = clock(kind)
        t0 = now()
        res = plan_grasp(wall_model, q0, down_pose(GOAL).float(), cfg)
        wall_s = now() - t0
        assert res.status == BUDGET_EXHAUSTED and res.q is None
        assert res.seconds["ompl_0"]["timed_out"] and res.seconds["ompl_0"]["motions"] > 0
        assert wall_s < 1.0 + res.seconds["ik"] + res.seconds["approach_0"] + 2.0

    def test_enough_budget_changes_nothing(self, q0, wall_model):
        cfg = PlanCfg(trajopt=NO_TRAJOPT, budget_s=120.0)
        res = plan_grasp(wall_model, q0, down_pose(GOAL).float(), cfg)
        assert res.status == SUCCESS and res.method == "ompl" and res.num_tried == 1
        _assert_collision_free(wall_model, res.q)


class TestGroup:
    """``PlanCfg.group``: the grasps of a group share one transit search, so a hard first grasp does not spend the
    budget a later one could use; one at a time (``group=1``) is the paper's order."""

    FREE = (0.95, 0.3, 0.12)            # on the scan end's side of the wall: a straight transit

    def test_group_reaches_the_easy_grasp_within_the_budget(self, q0, wall_model):
        grasps = torch.stack([down_pose(GOAL), down_pose(self.FREE)]).float()
        one = PlanCfg(trajopt=TestBudget.ENDLESS, budget_s=0.5, sampler=None)
        res = plan_grasp(wall_model, q0, grasps, one)
        assert res.status == BUDGET_EXHAUSTED and res.num_tried == 1       # stuck optimising the first grasp
        res = plan_grasp(wall_model, q0, grasps, replace(one, group=2))
        assert res.success and res.grasp_index == 1 and res.method == "straight" and res.num_tried == 2
        _assert_collision_free(wall_model, res.q)

    def test_group_keeps_the_order_when_both_are_easy(self, robot, q0):
        free = model_for(robot, box_grid())
        grasps = torch.stack([down_pose(self.FREE), down_pose(GOAL)]).float()
        for group in (1, 2, 5):
            res = plan_grasp(free, q0, grasps, PlanCfg(group=group))
            assert res.success and res.grasp_index == 0 and res.method == "straight"

    def test_group_setting(self):
        with pytest.raises(ValueError, match="group must be an integer >= 1, not 0"):
            PlanCfg(group=0)
