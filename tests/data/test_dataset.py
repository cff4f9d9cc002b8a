import numpy as np
import pytest

from bishtorch.data.dataset import stratified_folds, validation_split


def test_folds_partition_and_stratify():
    cats = ["a"] * 8 + ["b"] * 12 + ["c"] * 4
    folds = stratified_folds(cats, k=4, seed=1)
    assert len(folds) == 4
    all_test = np.concatenate([f.test for f in folds])
    np.testing.assert_array_equal(np.sort(all_test), np.arange(len(cats)))
    for f in folds:
        assert set(f.train).isdisjoint(f.test)
        counts = {c: sum(cats[i] == c for i in f.test) for c in "abc"}
        assert counts == {"a": 2, "b": 3, "c": 1}


def test_folds_are_seeded():
    cats = ["a"] * 8 + ["b"] * 8
    f1, f2 = stratified_folds(cats, 4, seed=0), stratified_folds(cats, 4, seed=0)
    f3 = stratified_folds(cats, 4, seed=1)
    assert all((x.test == y.test).all() for x, y in zip(f1, f2, strict=True))
    assert any((x.test != y.test).any() for x, y in zip(f1, f3, strict=True))


def test_folds_need_enough_objects_per_category():
    with pytest.raises(ValueError, match="too few: b \\(2\\)"):
        stratified_folds(["a"] * 4 + ["b"] * 2, k=4)


def test_validation_split_inside_train():
    cats = ["a"] * 10 + ["b"] * 10
    train = np.arange(0, 20, 1)[::1][:16]
    fit, val = validation_split(train, cats, fraction=0.25, seed=0)
    assert set(fit) | set(val) == set(train) and not set(fit) & set(val)
    assert len(val) == 4
