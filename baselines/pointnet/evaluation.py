"""Test-set predictions of a PointNet and the metrics of one fold (:mod:`bishtorch.metrics`)."""

from typing import NamedTuple

import numpy as np
from torch import Tensor

from baselines.pointnet.data import PartSpace
from bishtorch import metrics

__all__ = ["Predictions", "fold_metrics", "restricted_argmax"]


class Predictions(NamedTuple):
    """Test-set predictions of one model.

    Attributes:
        index: ``[O]`` indices into the source.
        cat_true, cat_pred: ``[O]`` category ids (``cat_pred`` = ``cat_true`` for a segmenter).
        labels_true, labels_pred: per cloud ``[N_i]`` global part ids (empty lists for a classifier).
    """

    index: np.ndarray
    cat_true: np.ndarray
    cat_pred: np.ndarray
    labels_true: list
    labels_pred: list


def restricted_argmax(logits: Tensor, category: Tensor, mask: Tensor) -> Tensor:
    """Argmax of ``[B, N, P]`` part logits over the parts of each cloud's category (TF evaluation)."""
    allowed = mask[category][:, None, :]  # [B, 1, P]
    return logits.float().masked_fill(~allowed, float("-inf")).argmax(-1)


def fold_metrics(space: PartSpace, cls: Predictions | None = None, seg: Predictions | None = None) -> dict:
    """Metrics of one fold's test predictions (:mod:`bishtorch.metrics`).

    Segmentation accuracy follows the paper: points of the clouds the classifier got right (all clouds when no
    classifier is given; the segmenter is fed the true category, which equals the predicted one on exactly
    those clouds).
    """
    out: dict = {}
    C = space.num_categories
    correct = None
    if cls is not None:
        out["cat_acc"] = metrics.categorization_accuracy(cls.cat_pred, cls.cat_true)
        out["per_category_acc"] = dict(
            zip(
                space.categories,
                metrics.per_category_accuracy(cls.cat_pred, cls.cat_true, C).tolist(),
                strict=True,
            )
        )
        out["confusion"] = metrics.confusion_matrix(cls.cat_pred, cls.cat_true, C).tolist()
        out["n_test"] = int(len(cls.index))
    if seg is not None:
        if cls is not None:
            pos = {int(i): k for k, i in enumerate(cls.index)}
            correct = np.array([cls.cat_pred[pos[int(i)]] == cls.cat_true[pos[int(i)]] for i in seg.index])
        acc = metrics.segmentation_accuracy(seg.labels_pred, seg.labels_true, correct)
        out["seg_acc"], out["seg_acc_per_object"] = acc.pooled, acc.per_object
        out["seg_acc_all_objects"], out["seg_n_objects"] = acc.all_objects, acc.n_objects
        parts = {c: space.category_parts(c) for c in range(C)}
        miou = metrics.part_miou(seg.labels_pred, seg.labels_true, seg.cat_true.tolist(), parts)
        out["instance_miou"], out["class_miou"] = miou.instance, miou.class_
        out["per_category_miou"] = {space.categories[c]: v for c, v in miou.per_category.items()}
        out["seg_points"] = int(sum(int((np.asarray(t) >= 0).sum()) for t in seg.labels_true))
    return out
