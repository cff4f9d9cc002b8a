"""Part-targeted grasp candidates (GPD-style, batched tensor ops) and analytic grasp quality.

Pose convention (:mod:`bishtorch.grasp.hand`): ``world <- hand`` with x = approach, y = closing direction,
z = hand axis, origin at the finger base centred between the fingers.
"""

from bishtorch.grasp.candidates import STAGES, CandidateCfg, GraspError, Grasps, generate_grasps
from bishtorch.grasp.hand import HandCfg, finger_joint_value, hand_to_gripper, to_gripper_frame
from bishtorch.grasp.planner import GraspPlan, part_mask, plan_grasps, plan_grasps_on_map
from bishtorch.grasp.quality import AnalyticScorer, GraspQuality, GraspScorer, QualityCfg, grasp_quality

__all__ = ["STAGES", "CandidateCfg", "GraspError", "Grasps", "generate_grasps", "HandCfg", "finger_joint_value",
           "hand_to_gripper", "to_gripper_frame", "GraspPlan", "part_mask", "plan_grasps", "plan_grasps_on_map",
           "AnalyticScorer", "GraspQuality", "GraspScorer", "QualityCfg", "grasp_quality"]
