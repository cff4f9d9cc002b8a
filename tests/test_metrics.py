"""Hand-worked examples of bishtorch.metrics."""

import math

import numpy as np
import pytest
import torch

from bishtorch import metrics


class TestCategorization:
    def test_accuracy(self):
        assert metrics.categorization_accuracy([0, 1, 1, 2], [0, 1, 2, 2]) == 75.0
        assert metrics.categorization_accuracy(torch.tensor([1, 1]), torch.tensor([1, 1])) == 100.0
        assert math.isnan(metrics.categorization_accuracy([], []))

    def test_exception(self):
        with pytest.raises(ValueError):
            metrics.categorization_accuracy([0, 1], [0])

    def test_confusion_and_per_category(self):
        pred, gt = [0, 1, 1, 2, 0], [0, 1, 2, 2, 2]
        m = metrics.confusion_matrix(pred, gt, 4)
        expected = np.zeros((4, 4), int)
        expected[0, 0] = expected[1, 1] = expected[2, 1] = expected[2, 2] = expected[2, 0] = 1
        np.testing.assert_array_equal(m, expected)
        acc = metrics.per_category_accuracy(pred, gt, 4)
        np.testing.assert_allclose(acc[:3], [100.0, 100.0, 100.0 / 3])
        assert math.isnan(acc[3])  # no cloud of class 3


class TestSegmentationAccuracy:
    def test_paper_definition(self):
        # cloud 0 (classified right): 3 of 4 points right; cloud 1 (wrong class): 0 of 2; cloud 2 (right): 1
        # of 1
        pred = [[0, 0, 1, 1], [1, 1], [2]]
        gt = [[0, 1, 1, 1], [0, 0], [2]]
        acc = metrics.segmentation_accuracy(pred, gt, correct=[True, False, True])
        assert acc.pooled == pytest.approx(100 * 4 / 5)  # points of correctly classified clouds
        assert acc.per_object == pytest.approx((75.0 + 100.0) / 2)
        assert acc.all_objects == pytest.approx(100 * 4 / 7)
        assert acc.n_objects == 2

    def test_unknown_labels_ignored(self):
        acc = metrics.segmentation_accuracy([np.array([0, 1, 1])], [np.array([0, -1, 0])])
        assert acc.pooled == 50.0 and acc.n_objects == 1

    def test_nothing_counted(self):
        acc = metrics.segmentation_accuracy([[0]], [[0]], correct=[False])
        assert math.isnan(acc.pooled) and acc.all_objects == 100.0 and acc.n_objects == 0


class TestPartIoU:
    def test_hand_example(self):
        # part 0: pred {0,1}, gt {0} -> 1/2; part 1: pred {2,3}, gt {1,2,3} -> 2/3; part 2 absent from both
        # -> 1
        iou = metrics.part_iou([0, 0, 1, 1], [0, 1, 1, 1], parts=[0, 1, 2])
        np.testing.assert_allclose(iou, [0.5, 2 / 3, 1.0])

    def test_part_predicted_but_absent(self):
        np.testing.assert_allclose(metrics.part_iou([5, 5], [4, 4], parts=[4, 5]), [0.0, 0.0])

    def test_instance_and_class_miou(self):
        parts = {"a": [0, 1], "b": [2, 3, 4]}
        pred = [[0, 0, 1, 1], [0, 1], [2, 3, 4]]
        gt = [[0, 0, 1, 1], [1, 1], [2, 3, 3]]
        # cloud 0: IoU (1, 1) -> 100; cloud 1: part 0 = 0/1, part 1 = 1/2 -> 25;
        # cloud 2: part 2 = 1, part 3 = 1/2, part 4 = 0/1 -> 50
        m = metrics.part_miou(pred, gt, ["a", "a", "b"], parts)
        assert m.instance == pytest.approx((100 + 25 + 50) / 3)
        assert m.per_category == pytest.approx({"a": 62.5, "b": 50.0})
        assert m.class_ == pytest.approx((62.5 + 50) / 2)
