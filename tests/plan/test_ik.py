"""Batched DLS IK: reaches FK-generated targets, stays inside the limits, reports unreachable targets."""

import pytest
import torch

from bishtorch.plan.ik import IKCfg, solve_ik
from bishtorch.robot.kinematics import Robot, pose_error
from bishtorch.testing.scenes.plan import down_pose


@pytest.fixture(scope="module")
def robot64():
    return Robot.load(dtype=torch.float64)


def _random_q(robot, n, seed, shrink=0.8):
    """Configurations in the middle ``shrink`` of the joint ranges (joint 6 within +-pi)."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.joint_limits
    mid, half = (lo + hi) / 2, shrink * (hi - lo) / 2
    half[5] = torch.pi
    return mid + half * (2 * torch.rand(n, 6, generator=g, dtype=torch.float64) - 1)


def _errors(robot, q, targets, frame="grasp_frame"):
    e = pose_error(robot.frame_pose(q, frame), targets)
    return e[:, :3].norm(dim=1), e[:, 3:].norm(dim=1)


class TestSolveIK:
    def test_reaches_fk_targets_from_random_seeds(self, robot64):
        targets = robot64.frame_pose(_random_q(robot64, 8, seed=1), "grasp_frame")
        res = solve_ik(robot64, targets, IKCfg(num_seeds=16, seed=3))
        assert res.q.shape == (8, 16, 6) and res.best.shape == (8, 6)
        assert bool(res.reachable.all())
        ep, er = _errors(robot64, res.best, targets)
        assert float(ep.max()) < 1e-4 and float(er.max()) < 1e-3
        # the reported errors are the real ones
        torch.testing.assert_close(res.err_pos[torch.arange(8), res.best_index], ep, atol=1e-9, rtol=0)
        torch.testing.assert_close(res.err_rot[torch.arange(8), res.best_index], er, atol=1e-9, rtol=0)
        assert bool((res.err_pos[res.converged] < 1e-4).all())

    def test_float32(self):
        robot = Robot.load(dtype=torch.float32)
        targets = robot.frame_pose(_random_q(robot, 4, seed=2).float(), "grasp_frame")
        res = solve_ik(robot, targets, IKCfg(num_seeds=16))
        assert res.q.dtype == torch.float32 and res.best.device == targets.device
        assert bool(res.reachable.all())
        ep, er = _errors(robot, res.best, targets)
        assert float(ep.max()) < 1e-4 and float(er.max()) < 1e-3

    def test_respects_joint_limits(self, robot64):
        lo, hi = robot64.joint_limits
        targets = robot64.frame_pose(_random_q(robot64, 6, seed=4), "grasp_frame")
        seeds = torch.randn(6, 8, 6, dtype=torch.float64) * 5.0  # far outside the limits
        res = solve_ik(robot64, targets, IKCfg(iters=60), seeds=seeds)
        assert bool(((res.q >= lo - 1e-12) & (res.q <= hi + 1e-12)).all())
        # a target whose only nearby solution needs joint 1 beyond its limit: the result stays inside
        q_out = torch.tensor([[3.05, 0.3, -1.9, 0.0, -1.0, 0.0]], dtype=torch.float64)  # joint 1 > 170 deg
        res = solve_ik(robot64, robot64.frame_pose(q_out, "grasp_frame"), IKCfg(num_seeds=4))
        assert bool(robot64.within_limits(res.q.reshape(-1, 6)).all())

    def test_unreachable(self, robot64):
        far = down_pose((2.6, 0.0, 0.4))  # ~2 m beyond the reach
        near = robot64.frame_pose(_random_q(robot64, 1, seed=5), "grasp_frame")[0]
        res = solve_ik(robot64, torch.stack([far, near]), IKCfg(num_seeds=8))
        assert res.reachable.tolist() == [False, True]
        assert not bool(res.converged[0].any())
        assert float(res.err_pos[0].min()) > 1.0

    def test_q_ref_preferred(self, robot64):
        q_true = _random_q(robot64, 3, seed=6)
        targets = robot64.frame_pose(q_true, "grasp_frame")
        res = solve_ik(robot64, targets, IKCfg(num_seeds=8), q_ref=q_true)
        torch.testing.assert_close(res.best, q_true, atol=1e-3, rtol=0)
        assert res.best_index.tolist() == [0, 0, 0]  # seed 0 is q_ref

    def test_batch_equals_loop(self, robot64):
        targets = robot64.frame_pose(_random_q(robot64, 3, seed=7), "grasp_frame")
        seeds = _random_q(robot64, 5, seed=8)
        batch = solve_ik(robot64, targets, IKCfg(), seeds=seeds)
        for t in range(3):
            one = solve_ik(robot64, targets[t], IKCfg(), seeds=seeds)
            torch.testing.assert_close(one.q[0], batch.q[t], atol=1e-9, rtol=0)
            assert one.converged[0].tolist() == batch.converged[t].tolist()

    def test_exception(self, robot64):
        with pytest.raises(ValueError):
            solve_ik(robot64, torch.eye(3, dtype=torch.float64))
        with pytest.raises(ValueError):
            solve_ik(robot64, torch.eye(4, dtype=torch.float64)[None], seeds=torch.zeros(2, 3, 6))
        with pytest.raises(ValueError):
            IKCfg(num_seeds=0)
