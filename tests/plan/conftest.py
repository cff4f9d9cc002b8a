"""The planning tests run many small tensor ops: one torch thread avoids two threads waiting on each other on a
shared 2-core machine (the results do not depend on it). Shared fixtures: the robot, the scan end, the wall
scene (:data:`bishtorch.testing.scenes.plan.WALL`)."""

import pytest
import torch

from bishtorch.robot.kinematics import Robot
from bishtorch.testing.scenes.plan import Q_SCAN_END, WALL, box_grid, model_for
from tests.conftest import one_torch_thread

_one_thread = pytest.fixture(autouse=True, scope="module")(one_torch_thread)


@pytest.fixture(scope="module")
def robot():
    return Robot.load(dtype=torch.float32)


@pytest.fixture(scope="module")
def q0():
    return torch.tensor(Q_SCAN_END)


@pytest.fixture(scope="module")
def wall_model(robot):
    return model_for(robot, box_grid([WALL]))
