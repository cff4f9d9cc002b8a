"""The orchestration layer: the one scene-to-grasp flow and the part-based grasping task.

:mod:`~bishtorch.task.flow` runs scan -> fuse -> clusters -> viewpoint filter -> BiSH-PA (settings
:class:`SceneStagesCfg` / :class:`ScenePipelineCfg`, result :class:`SceneResult`, error policy ``errors="raise"`` or
``"record"``); :mod:`~bishtorch.task.grasping` chooses the target cluster and plans the grasp and the motion on
that result (:func:`grasp_scene`, :func:`grasp_task`). The image bank of a dataset (:mod:`~bishtorch.task.bank`),
the records, pictures and files of a run (:mod:`~bishtorch.task.records`, :mod:`~bishtorch.task.pictures`,
:mod:`~bishtorch.task.outputs`) and the simulated RD-like builder (:mod:`~bishtorch.task.rd_build`) sit beside it.
"""

from bishtorch.task.bank import bank_cache_path, segmenter_cfg, segmenter_for
from bishtorch.task.flow import (
    ClusterResult,
    ScenePipelineCfg,
    SceneResult,
    SceneStagesCfg,
    fuse_and_cluster,
    run_scene,
    segment_cluster,
    segment_clusters,
    segment_map,
    segment_scan,
)
from bishtorch.task.grasping import (
    CAUSES,
    CLASSIFICATION,
    GRASP_PLANNING,
    MOTION_PLANNING,
    NO_VIEW,
    NOT_OBSERVED,
    PHASES,
    SEGMENTATION,
    TaskError,
    TaskResult,
    choose_target,
    evaluate_grasp,
    grasp_scene,
    grasp_task,
    part_index,
)
from bishtorch.task.look_again import LookAgainCfg, ViewChoice, choose_views, look_again, look_again_reason
from bishtorch.task.recorded import BankSource, grasp_recording, segment_recording
from bishtorch.task.records import cluster_records, grasp_record, start_configuration
from bishtorch.task.refine import RefineCfg, RefineResult, refine_grasps
from bishtorch.task.settings import TaskCfg
from bishtorch.task.world import clear_spheres, collision_world

__all__ = [
    "CAUSES", "CLASSIFICATION", "GRASP_PLANNING", "MOTION_PLANNING", "NO_VIEW", "NOT_OBSERVED", "PHASES",
    "SEGMENTATION", "LookAgainCfg", "RefineCfg", "RefineResult", "ViewChoice", "choose_views", "look_again",
    "look_again_reason", "refine_grasps",
    "ClusterResult", "SceneResult", "ScenePipelineCfg", "SceneStagesCfg", "TaskCfg", "TaskError", "TaskResult",
    "bank_cache_path", "choose_target", "clear_spheres", "collision_world", "evaluate_grasp", "fuse_and_cluster",
    "grasp_scene", "grasp_task", "part_index", "run_scene", "segment_cluster", "segment_clusters", "segment_map",
    "segment_scan", "segmenter_cfg", "segmenter_for", "BankSource", "cluster_records", "grasp_record",
    "grasp_recording", "segment_recording", "start_configuration",
]
