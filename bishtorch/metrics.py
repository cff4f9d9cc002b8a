"""Evaluation metrics shared by BiSH-PA and the baselines (pure numpy; torch tensors are accepted).

Definitions follow the paper (section IV) and the PointNet part-segmentation evaluation:

- *categorization accuracy*: percentage of test clouds whose predicted category is right;
- *segmentation accuracy* (paper): percentage of the points of the **correctly classified** clouds whose
  predicted part label equals the ground truth, pooled over points (:func:`segmentation_accuracy` also returns
  the per-object mean and the accuracy over all objects);
- *part mIoU* (PointNet): per cloud, the IoU of every part of its category (a part absent from both the
  prediction and the ground truth counts as IoU 1), averaged over the category's parts; *instance* mIoU is the
  mean over clouds, *class* mIoU the mean over categories of the per-category means.

Points whose ground-truth label is negative (``-1`` = unknown) are ignored everywhere.
"""

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = [
    "SegAccuracy",
    "MIoU",
    "categorization_accuracy",
    "confusion_matrix",
    "per_category_accuracy",
    "segmentation_accuracy",
    "part_iou",
    "part_miou",
]


def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def categorization_accuracy(pred, gt) -> float:
    """Percentage of clouds classified right.

    Args:
        pred: ``[O]`` predicted category ids.
        gt: ``[O]`` true category ids.

    Returns:
        accuracy in percent (``nan`` for no clouds).

    Example:
        >>> categorization_accuracy([0, 1, 1, 2], [0, 1, 2, 2])
        75.0
    """
    pred, gt = _np(pred).ravel(), _np(gt).ravel()
    if pred.shape != gt.shape:
        raise ValueError(f"pred {pred.shape} and gt {gt.shape} differ")
    return float(100.0 * np.mean(pred == gt)) if gt.size else float("nan")


def confusion_matrix(pred, gt, num_classes: int) -> np.ndarray:
    """Counts ``M[t, p]`` of clouds of true class ``t`` predicted as ``p``.

    Args:
        pred, gt: ``[O]`` class ids in ``[0, num_classes)``.
        num_classes: ``C``.

    Returns:
        ``[C, C]`` int64, rows = truth, columns = prediction.
    """
    pred, gt = _np(pred).ravel().astype(np.int64), _np(gt).ravel().astype(np.int64)
    m = np.zeros((num_classes, num_classes), np.int64)
    np.add.at(m, (gt, pred), 1)
    return m


def per_category_accuracy(pred, gt, num_classes: int) -> np.ndarray:
    """Accuracy (percent) of each true class; ``nan`` for a class without clouds. ``[C]`` float64."""
    m = confusion_matrix(pred, gt, num_classes)
    n = m.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, 100.0 * np.diag(m) / np.maximum(n, 1), np.nan)


class SegAccuracy(NamedTuple):
    """Point-label accuracies, in percent.

    Attributes:
        pooled: the paper's metric: correct points / points, over the correctly classified clouds.
        per_object: mean over the correctly classified clouds of each cloud's accuracy.
        all_objects: correct points / points over every cloud (classification ignored).
        n_objects: number of correctly classified clouds counted by ``pooled`` and ``per_object``.
    """

    pooled: float
    per_object: float
    all_objects: float
    n_objects: int


def segmentation_accuracy(pred_labels: Sequence, gt_labels: Sequence, correct=None) -> SegAccuracy:
    """Segmentation accuracy as the paper defines it, plus two variants.

    Args:
        pred_labels: per cloud, ``[N_i]`` predicted part labels.
        gt_labels: per cloud, ``[N_i]`` true part labels (negative = ignored).
        correct: ``[O]`` bool, whether cloud ``i`` was classified right (``None`` = all right).

    Returns:
        :class:`SegAccuracy`; ``nan`` entries when nothing is counted.

    Example:
        >>> segmentation_accuracy([[0, 0, 1, 1], [1, 1]], [[0, 1, 1, 1], [0, 0]], correct=[True, False])
        SegAccuracy(pooled=75.0, per_object=75.0, all_objects=50.0, n_objects=1)
    """
    if len(pred_labels) != len(gt_labels):
        raise ValueError(f"{len(pred_labels)} predictions for {len(gt_labels)} clouds")
    correct = np.ones(len(gt_labels), bool) if correct is None else _np(correct).astype(bool).ravel()
    hits, counts = [], []
    for p, g in zip(pred_labels, gt_labels, strict=True):
        p, g = _np(p).ravel(), _np(g).ravel()
        if p.shape != g.shape:
            raise ValueError(f"prediction {p.shape} and ground truth {g.shape} differ")
        valid = g >= 0
        hits.append(int(np.sum((p == g) & valid)))
        counts.append(int(np.sum(valid)))
    hits, counts = np.asarray(hits, np.int64), np.asarray(counts, np.int64)
    sel = correct & (counts > 0)

    def ratio(h, n):
        return float(100.0 * h / n) if n > 0 else float("nan")

    per_obj = float(np.mean(100.0 * hits[sel] / counts[sel])) if sel.any() else float("nan")
    return SegAccuracy(
        ratio(hits[sel].sum(), counts[sel].sum()), per_obj, ratio(hits.sum(), counts.sum()), int(sel.sum())
    )


def part_iou(pred, gt, parts: Sequence[int]) -> np.ndarray:
    """IoU of each part of one cloud.

    Args:
        pred: ``[N]`` predicted labels.
        gt: ``[N]`` true labels (negative = ignored, with their predictions).
        parts: the part ids of the cloud's category, ``[P]``.

    Returns:
        ``[P]`` float64 IoU; 1 for a part absent from both prediction and ground truth.

    Example:
        >>> part_iou([0, 0, 1, 1], [0, 1, 1, 1], parts=[0, 1, 2]).round(3).tolist()
        [0.5, 0.667, 1.0]
    """
    pred, gt = _np(pred).ravel(), _np(gt).ravel()
    valid = gt >= 0
    pred, gt = pred[valid], gt[valid]
    out = np.empty(len(parts), np.float64)
    for j, part in enumerate(parts):
        p, g = pred == part, gt == part
        union = np.sum(p | g)
        out[j] = 1.0 if union == 0 else np.sum(p & g) / union
    return out


class MIoU(NamedTuple):
    """Part mIoU, in percent.

    Attributes:
        instance: mean over clouds of each cloud's mean part IoU.
        class_: mean over categories of the per-category instance means.
        per_category: category -> mean over its clouds.
    """

    instance: float
    class_: float
    per_category: dict


def part_miou(pred_labels: Sequence, gt_labels: Sequence, categories: Sequence, category_parts: dict) -> MIoU:
    """Instance and class part mIoU (PointNet convention).

    Args:
        pred_labels: per cloud, ``[N_i]`` predicted labels.
        gt_labels: per cloud, ``[N_i]`` true labels.
        categories: ``[O]`` category (any hashable) of each cloud.
        category_parts: category -> its part ids.

    Returns:
        :class:`MIoU` (``nan`` for no clouds).
    """
    ious: dict = {}
    for p, g, c in zip(pred_labels, gt_labels, categories, strict=True):
        ious.setdefault(c, []).append(100.0 * float(np.mean(part_iou(p, g, category_parts[c]))))
    if not ious:
        return MIoU(float("nan"), float("nan"), {})
    flat = [v for vs in ious.values() for v in vs]
    per_cat = {c: float(np.mean(v)) for c, v in ious.items()}
    return MIoU(float(np.mean(flat)), float(np.mean(list(per_cat.values()))), per_cat)
