"""Robot adapter: FK equals the modified-DH product, limits, batch == loop, Jacobian, IK, device / dtype."""

import math

import numpy as np
import pytest
import torch

from bishtorch.robot.kinematics import Robot, pose_error
from bishtorch.robot.urdf import SMART_SIX_LIMITS_DEG, SMART_SIX_MDH


def _mdh(alpha, a, d, theta):
    """Craig's modified DH, written out independently: Rx(alpha) Tx(a) Rz(theta) Tz(d)."""
    rx = np.eye(4)
    rx[1:3, 1:3] = [[np.cos(alpha), -np.sin(alpha)], [np.sin(alpha), np.cos(alpha)]]
    tx = np.eye(4)
    tx[0, 3] = a
    rz = np.eye(4)
    rz[0:2, 0:2] = [[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]]
    tz = np.eye(4)
    tz[2, 3] = d
    return rx @ tx @ rz @ tz


def _dh_chain(q):
    Ts, T = [], np.eye(4)
    for (alpha, a, d, off), qi in zip(SMART_SIX_MDH, q, strict=True):
        T = T @ _mdh(alpha, a, d, qi + off)
        Ts.append(T)
    Ts.append(T @ _mdh(np.pi, 0.0, 0.0, np.pi))  # row 7: fixed flange flip
    return Ts


@pytest.fixture(scope="module")
def robot64():
    return Robot.load(dtype=torch.float64)


def _random_q(robot, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.joint_limits
    return lo + (hi - lo) * torch.rand(n, 6, generator=g, dtype=torch.float64)


def test_fk_matches_modified_dh(robot64):
    q = _random_q(robot64, 32)
    fk = robot64.forward(q, [f"link_{i}" for i in range(1, 7)] + ["flange"])
    for b in range(len(q)):
        ref = _dh_chain(q[b].numpy())
        for i, name in enumerate([f"link_{i}" for i in range(1, 7)] + ["flange"]):
            np.testing.assert_allclose(fk[name][b].numpy(), ref[i], atol=1e-6, rtol=0)


def test_joint_limits(robot64):
    lo, hi = robot64.joint_limits
    ref = torch.tensor(SMART_SIX_LIMITS_DEG, dtype=torch.float64) * math.pi / 180
    torch.testing.assert_close(lo, ref[:, 0])
    torch.testing.assert_close(hi, ref[:, 1])
    assert robot64.finger_upper == pytest.approx(0.04)
    assert bool(robot64.within_limits(_random_q(robot64, 8)).all())
    assert not bool(robot64.within_limits(hi[None] + 0.01).any())


def test_batch_equals_loop(robot64):
    q = _random_q(robot64, 5, seed=1)
    batch = robot64.forward(q)
    for b in range(5):
        single = robot64.forward(q[b:b + 1])
        for name in batch:
            torch.testing.assert_close(batch[name][b], single[name][0], atol=1e-12, rtol=0)
    J = robot64.jacobian(q, "grasp_frame")
    for b in range(5):
        torch.testing.assert_close(J[b], robot64.jacobian(q[b:b + 1], "grasp_frame")[0], atol=1e-12, rtol=0)


def test_tool_frames(robot64):
    q = _random_q(robot64, 4, seed=2)
    fk = robot64.forward(q, ["flange", "grasp_frame", "camera_optical"], opening=0.05)
    # Camera and grasp frames look along the flange z axis (approach direction).
    for name in ("grasp_frame", "camera_optical"):
        torch.testing.assert_close(fk[name][:, :3, 2], fk["flange"][:, :3, 2], atol=1e-12, rtol=0)
    for T in fk.values():  # rigid transforms
        R = T[:, :3, :3]
        torch.testing.assert_close(R @ R.transpose(1, 2), torch.eye(3, dtype=R.dtype).expand_as(R), atol=1e-12, rtol=0)
    fingers = robot64.forward(q, ["finger_left", "finger_right"], opening=0.05)
    gap = (fingers["finger_left"][:, :3, 3] - fingers["finger_right"][:, :3, 3]).norm(dim=1)
    closed = robot64.forward(q, ["finger_left", "finger_right"])
    gap0 = (closed["finger_left"][:, :3, 3] - closed["finger_right"][:, :3, 3]).norm(dim=1)
    torch.testing.assert_close(gap - gap0, torch.full_like(gap, 0.05))  # mimic: both fingers move


def test_jacobian_finite_differences(robot64):
    q = _random_q(robot64, 3, seed=3)
    J = robot64.jacobian(q, "camera_optical")
    eps = 1e-6
    T0 = robot64.frame_pose(q, "camera_optical")
    for j in range(6):
        dq = torch.zeros_like(q)
        dq[:, j] = eps
        T1 = robot64.frame_pose(q + dq, "camera_optical")
        torch.testing.assert_close(pose_error(T0, T1) / eps, J[:, :, j], atol=1e-5, rtol=0)
    with pytest.raises(ValueError):
        robot64.jacobian(q, "finger_left")


def test_inverse_reaches_fk_pose(robot64):
    q_true = torch.tensor([[0.2, 0.3, -1.9, 0.4, -0.9, 0.5]], dtype=torch.float64)
    goal = robot64.frame_pose(q_true, "camera_optical")
    q, ok = robot64.inverse(goal, "camera_optical", q_true + 0.1)
    assert bool(ok.all()) and bool(robot64.within_limits(q).all())
    err = pose_error(robot64.frame_pose(q, "camera_optical"), goal)
    assert float(err.abs().max()) < 1e-4


def test_to_dtype_device(device):
    r = Robot.load(dtype=torch.float64)
    r32 = r.to(device, torch.float32)
    q = torch.tensor([[0.1, 0.2, -1.5, 0.3, -0.4, 0.5]], dtype=torch.float64)
    T32 = r32.frame_pose(q.to(device, torch.float32), "grasp_frame")
    assert T32.dtype == torch.float32 and T32.device.type == device.type
    assert r32.q_lower.dtype == torch.float32 and r32.q_lower.device.type == device.type
    torch.testing.assert_close(T32.cpu().double(), r.frame_pose(q, "grasp_frame"), atol=1e-5, rtol=0)
