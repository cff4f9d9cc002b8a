"""Parallel-jaw hand geometry (GPD's ``HandGeometry``) and the hand-frame convention of this package.

Hand frame (GPD's ``Hand``; every pose in :mod:`bishtorch.grasp` is ``world <- hand``):

- ``x`` = approach (from the palm towards the fingertips, into the object),
- ``y`` = binormal = closing direction (from the left finger to the right finger),
- ``z`` = hand axis (finger height direction; GPD's ``getAxis``),
- origin = the base of the fingers, centred between them (GPD's ``position``).

In this frame the closing region is the box ``0 < x < hand_depth``, ``|y| < aperture / 2``,
``|z| < hand_height / 2``; the fingers are ``finger_width`` thick boxes beside it
(``aperture / 2 <= |y| <= aperture / 2 + finger_width``) and the palm box lies behind ``x = 0``.

The robot's ``gripper_base`` frame (:mod:`bishtorch.robot.urdf`: ``z`` = approach, ``y`` = closing) is
``hand @ T_hand_gripper`` with :func:`hand_to_gripper` (see :func:`to_gripper_frame`).
"""

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from bishtorch.robot.urdf import GripperCfg

__all__ = ["HandCfg", "hand_to_gripper", "to_gripper_frame", "finger_joint_value"]


@dataclass(frozen=True)
class HandCfg:
    """Two-finger hand geometry (metres). Defaults: GPD ``cfg/hand_geometry.cfg`` (reference_notes B.2).

    Attributes:
        finger_width: finger thickness along the closing direction.
        hand_outer_diameter: distance between the outer faces of the open fingers
            (``aperture + 2 * finger_width``).
        hand_depth: finger length, base to tip, along the approach.
        hand_height: finger extent along the hand axis.
        init_bite: initial fingertip depth past the sample point, along the approach.
        palm_depth, palm_width, palm_height: the palm / housing box behind the finger base (approach, closing,
            axis extents). Not in GPD (whose palm test is "no point behind the finger base", B.1 step 6); the
            defaults are a thin plate as wide as the hand.
    """

    finger_width: float = 0.01
    hand_outer_diameter: float = 0.12
    hand_depth: float = 0.06
    hand_height: float = 0.02
    init_bite: float = 0.01
    palm_depth: float = 0.02
    palm_width: float = 0.12
    palm_height: float = 0.02

    def __post_init__(self):
        if min(self.finger_width, self.hand_depth, self.hand_height) <= 0:
            raise ValueError("finger_width, hand_depth and hand_height must be positive")
        if self.aperture <= 0:
            raise ValueError("hand_outer_diameter must exceed 2 * finger_width")
        if not 0 <= self.init_bite <= self.hand_depth:
            raise ValueError("init_bite must lie in [0, hand_depth]")
        if min(self.palm_depth, self.palm_width, self.palm_height) < 0:
            raise ValueError("palm sizes must be >= 0")

    @property
    def aperture(self) -> float:
        """Largest object width the open hand can take (``outer_diameter - 2 * finger_width``)."""
        return self.hand_outer_diameter - 2.0 * self.finger_width

    @property
    def nn_radius(self) -> float:
        """GPD's neighbourhood radius of the hand search: ``max(outer - finger_width, depth, height / 2)``."""
        return max(self.hand_outer_diameter - self.finger_width, self.hand_depth, self.hand_height / 2)

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about the hand origin that holds the fingers and the palm box."""
        half_w = max(self.hand_outer_diameter, self.palm_width) / 2
        half_h = max(self.hand_height, self.palm_height) / 2
        return math.sqrt(max(self.hand_depth, self.palm_depth) ** 2 + half_w**2 + half_h**2)

    @classmethod
    def from_gripper(cls, gripper: GripperCfg = GripperCfg(), init_bite: float = 0.01) -> "HandCfg":
        """The robot's own gripper (:class:`bishtorch.robot.urdf.GripperCfg`) as a hand.

        Finger box ``(x, y, z)`` = (height, width, depth) and housing box ``(x, y, z)`` = (height, width,
        depth) in ``gripper_base`` axes; fully open, the inner finger faces are ``closed_gap + max_opening``
        apart.
        """
        fx, fy, fz = gripper.finger_size
        bx, by, bz = gripper.body_size
        return cls(finger_width=fy, hand_outer_diameter=gripper.closed_gap + gripper.max_opening + 2 * fy,
                   hand_depth=fz, hand_height=fx, init_bite=init_bite, palm_depth=bz, palm_width=by,
                   palm_height=bx)


def hand_to_gripper(hand: HandCfg, frame: str = "gripper_base", dtype=torch.float64, device=None) -> Tensor:
    """``[4, 4]`` transform ``hand <- frame`` for the robot frames ``gripper_base`` and ``grasp_frame``.

    ``gripper_base`` has ``z`` = approach, ``y`` = closing, ``x = y x z`` (= hand ``-z``), origin
    ``palm_depth`` behind the finger base (valid for :meth:`HandCfg.from_gripper`); ``grasp_frame`` has the
    same axes, origin halfway along the fingers.
    """
    offsets = {"gripper_base": -hand.palm_depth, "grasp_frame": hand.hand_depth / 2}
    if frame not in offsets:
        raise ValueError(f"frame must be one of {sorted(offsets)}, got {frame!r}")
    T = torch.zeros(4, 4, dtype=dtype, device=device)
    T[2, 0] = -1.0  # frame x = hand -z
    T[1, 1] = 1.0  # frame y = hand y
    T[0, 2] = 1.0  # frame z = hand x
    T[0, 3] = offsets[frame]
    T[3, 3] = 1.0
    return T


def to_gripper_frame(poses: Tensor, hand: HandCfg, frame: str = "gripper_base") -> Tensor:
    """Hand poses ``[G, 4, 4]`` (``world <- hand``) -> ``world <- frame`` poses ``[G, 4, 4]`` of the robot."""
    return poses @ hand_to_gripper(hand, frame, poses.dtype, poses.device)


def finger_joint_value(width: Tensor, gripper: GripperCfg = GripperCfg(), clearance: float = 0.0) -> Tensor:
    """Gripper ``opening`` of :meth:`bishtorch.robot.kinematics.Robot.forward` that leaves ``width [G]``
    (plus ``clearance``) between the fingers, clamped to ``[0, max_opening]``."""
    return (width + clearance - gripper.closed_gap).clamp(0.0, gripper.max_opening)
