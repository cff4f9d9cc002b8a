"""bishtorch: batched PyTorch BiSH projective analysis for part-based grasp planning.

What a user imports, from the packages that hold it (resolved on first use, so ``import bishtorch`` stays cheap and
the packages' layers stay as they are; README, "Architecture")::

    from bishtorch import BishSegmenter, SegmenterCfg, DataCfg, ObjectDataset, stratified_folds
    from bishtorch import ScenePipelineCfg, run_scene, segment_scan, grasp_scene, TaskCfg
    from bishtorch import read_recording, recording_to_scan, write_recording
"""

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    # the segmenter and its settings (bishtorch.pipeline)
    "BishSegmenter": "bishtorch.pipeline.segmenter", "SegmenterCfg": "bishtorch.pipeline.segmenter",
    "BishCfg": "bishtorch.pipeline.segmenter", "Prediction": "bishtorch.pipeline.segmenter",
    "BankCfg": "bishtorch.pipeline.bank", "ImageBank": "bishtorch.pipeline.bank",
    "RenderCfg": "bishtorch.pipeline.render", "ViewsCfg": "bishtorch.pipeline.views",
    # datasets and folds (bishtorch.data)
    "DataCfg": "bishtorch.data", "ObjectDataset": "bishtorch.data", "Fold": "bishtorch.data",
    "stratified_folds": "bishtorch.data", "RDSimDataset": "bishtorch.data", "SurfelCloud": "bishtorch.structures",
    "LabeledMesh": "bishtorch.structures",
    # the scene pipeline and the task (bishtorch.task)
    "SceneStagesCfg": "bishtorch.task", "ScenePipelineCfg": "bishtorch.task", "SceneResult": "bishtorch.task",
    "ClusterResult": "bishtorch.task", "run_scene": "bishtorch.task", "segment_scan": "bishtorch.task",
    "segment_map": "bishtorch.task", "fuse_and_cluster": "bishtorch.task", "TaskCfg": "bishtorch.task",
    "TaskResult": "bishtorch.task", "grasp_scene": "bishtorch.task", "grasp_task": "bishtorch.task",
    "SceneError": "bishtorch.sensor",
    # recordings (bishtorch.io)
    "Recording": "bishtorch.io", "RecordingError": "bishtorch.io", "read_recording": "bishtorch.io",
    "recording_to_scan": "bishtorch.io", "write_recording": "bishtorch.io", "append_derived": "bishtorch.io",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'bishtorch' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
