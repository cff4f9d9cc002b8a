"""PointNet baselines (plain and transfer-learned) trained on the shared folds; see ``bishtorch train``.

Names are imported lazily (PEP 562), so ``import baselines.pointnet.model`` does not pull in the data layer
(scikit-learn, trimesh), which keeps DDP worker start-up short.
"""

import importlib

_EXPORTS = {
    "PartSpace": "data",
    "PointNetDataset": "data",
    "PointNetCfg": "model",
    "PointNetCls": "model",
    "PointNetSeg": "model",
    "feature_transform_regularizer": "model",
    "TrainCfg": "config",
    "Trainer": "trainer",
    "fold_metrics": "evaluation",
    "TransferCfg": "config",
    "load_trunk": "transfer",
    "pretrain": "transfer",
    "TrainRunCfg": "config",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"baselines.pointnet.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'baselines.pointnet' has no attribute {name!r}")
