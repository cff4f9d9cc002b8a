"""Motion planning to a grasp: batched IK, a sphere / distance-field collision model, trajectory optimisation
with a dense validator and an RRT-Connect fallback (OMPL's, or the hand-written one), within an optional time budget
(paper Sec. III-E, without MoveIt)."""

from bishtorch.plan.collision import (
    CollisionCfg,
    CollisionModel,
    DistanceField,
    LinkSpheres,
    SphereFitCfg,
    clear_near_points,
    collision_primitives,
    fit_link_spheres,
    obstacle_mask,
)
from bishtorch.plan.ik import IKCfg, IKResult, sample_configurations, solve_ik
from bishtorch.plan.rrt import RRTCfg, rrt_connect
from bishtorch.plan.sampling import OMPLCfg, ompl_connect
from bishtorch.plan.trajopt import (
    APPROACH_BLOCKED,
    BUDGET_EXHAUSTED,
    GOAL_IN_COLLISION,
    NO_PATH,
    START_INVALID,
    SUCCESS,
    UNREACHABLE,
    PlanCfg,
    PlanResult,
    TrajOptCfg,
    approach_poses,
    optimize_trajectories,
    plan_grasp,
    plan_joint_path,
)
from bishtorch.plan.validate import densify, path_valid, validate_paths

__all__ = ["APPROACH_BLOCKED", "BUDGET_EXHAUSTED", "GOAL_IN_COLLISION", "NO_PATH", "START_INVALID", "SUCCESS",
           "UNREACHABLE", "CollisionCfg", "CollisionModel", "DistanceField", "IKCfg", "IKResult", "LinkSpheres",
           "OMPLCfg", "PlanCfg", "PlanResult", "RRTCfg", "SphereFitCfg", "TrajOptCfg", "approach_poses",
           "clear_near_points", "collision_primitives", "densify", "fit_link_spheres", "obstacle_mask", "ompl_connect",
           "optimize_trajectories", "path_valid", "plan_grasp", "plan_joint_path", "rrt_connect",
           "sample_configurations", "solve_ik", "validate_paths"]
