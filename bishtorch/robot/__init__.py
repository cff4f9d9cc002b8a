"""Robot model: a URDF of a Comau SMART SiX-like arm with gripper and eye-in-hand camera, and its kinematics."""

from bishtorch.robot.kinematics import Robot, pose_error, rotation_vector
from bishtorch.robot.urdf import (
           ARM_JOINTS,
           DEFAULT_URDF,
           SMART_SIX_MDH,
           UrdfCfg,
           mdh_transform,
           urdf_string,
           write_urdf,
)

__all__ = ["ARM_JOINTS", "DEFAULT_URDF", "SMART_SIX_MDH", "Robot", "UrdfCfg", "mdh_transform", "pose_error",
           "rotation_vector", "urdf_string", "write_urdf"]
