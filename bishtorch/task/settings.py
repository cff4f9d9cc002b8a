"""Settings of the part-based grasping task (:class:`TaskCfg`)."""

from dataclasses import dataclass, field

from bishtorch.grasp import CandidateCfg, HandCfg, QualityCfg
from bishtorch.pipeline.segmenter import MIN_POINTS
from bishtorch.plan.collision import CollisionCfg
from bishtorch.plan.trajopt import PlanCfg
from bishtorch.task.refine import RefineCfg

__all__ = ["TaskCfg"]


@dataclass(frozen=True)
class TaskCfg:
    """Settings of :func:`grasp_task` (typed; Hydra stays in ``bishtorch.cli``).

    Attributes:
        hand: the gripper used for the candidates and the closing region (default: the robot's own gripper,
            ``configs/hand/smart_six.yaml``).
        candidates: GPD-style candidate settings.
        quality: analytic score settings.
        plan: IK + motion planning settings (``plan.ik.frame`` = ``grasp_frame``); ``max_goals = 16`` pre-grasp IK
            solutions per grasp (the planner keeps the closest ``max_goals`` to the start *before* its collision
            test, so with its default 4 a grasp whose 4 nearest solutions collide is dropped although a farther
            one is free).
        collision: the robot's collision model settings.
        max_grasps: candidates tried by the motion planner, in decreasing score order.
        clear_radius: obstacles cleared around the target object's points [m]; ``None`` = ``2 R_octree``.
        clear_robot: clear the volume swept by the robot's spheres along the scan path (module docstring).
        robot_clear_margin: padding of the swept spheres [m]; ``None`` = the model's voxel radius + 2 voxels
            (enough for the conservative lower-bound validator to accept the scan configurations).
        robot_clear_step_deg: joint step of the densified scan path whose sphere volumes are cleared [deg].
        min_cluster_points: a cluster needs this many points to be categorized (BiSH-PA's minimum).
        table_plane: model the table top as the fitted plane (exact distance) instead of its voxel layer
            (module docstring).
        table_keep_height: voxels of the table layer that hold a map point higher than this above the plane
            (an object's bottom) stay obstacles [m].
        refine: when no candidate can be reached, refine the best ones through the kinematics and plan them
            (:mod:`bishtorch.task.refine`; beyond the paper); ``None`` = off.
        unknown_free: treat the grid's unknown voxels as free (an optimistic world: the look-again test of
            whether only unknown space blocks the grasps); off in every real plan.
    """

    hand: HandCfg = field(default_factory=HandCfg.from_gripper)
    candidates: CandidateCfg = field(default_factory=CandidateCfg)
    quality: QualityCfg = field(default_factory=QualityCfg)
    plan: PlanCfg = field(default_factory=lambda: PlanCfg(max_goals=16))
    collision: CollisionCfg = field(default_factory=CollisionCfg)
    max_grasps: int = 40
    clear_radius: float | None = None
    clear_robot: bool = True
    robot_clear_margin: float | None = None
    robot_clear_step_deg: float = 5.0
    min_cluster_points: int = MIN_POINTS
    table_plane: bool = True
    table_keep_height: float = 0.005
    refine: RefineCfg | None = None
    unknown_free: bool = False

    def __post_init__(self):
        if self.max_grasps < 1 or self.robot_clear_step_deg <= 0 or self.min_cluster_points < 1:
            raise ValueError("need max_grasps >= 1, robot_clear_step_deg > 0 and min_cluster_points >= 1")
