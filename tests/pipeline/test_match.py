import numpy as np
import pytest
import torch

from bishtorch.pipeline.match import argmin_first, category_scores


def category_scores_naive(D, cat, C, variant):
    B, V, P = D.shape
    out = np.full((B, C), np.inf)
    for b in range(B):
        for c in range(C):
            cols = [p for p in range(P) if cat[p] == c]
            if not cols:
                continue
            s1 = sum(min(D[b, v, p] for p in cols) for v in range(V))
            s2 = sum(min(D[b, v, p] for v in range(V)) for p in cols)
            out[b, c] = s1 if variant == "released" else min(s1, s2)
    return out


@pytest.mark.parametrize("variant", ["released", "symmetric"])
def test_category_scores_match_naive(variant):
    g = torch.Generator().manual_seed(1)
    D = torch.randint(0, 50, (3, 5, 7), generator=g)
    cat = torch.tensor([0, 0, 2, 2, 2, 0, 2])                # category 1 has no image
    got = category_scores(D, cat, 3, variant).numpy()
    np.testing.assert_array_equal(got, category_scores_naive(D.numpy(), cat.numpy(), 3, variant))
    assert np.isinf(got[:, 1]).all()


def test_symmetric_can_differ_from_released():
    D = torch.tensor([[[0, 9], [0, 9], [0, 9]]])            # 3 test views, 2 images of one category
    assert category_scores(D, torch.tensor([0, 0]), 1, "released").item() == 0
    assert category_scores(D, torch.tensor([0, 0]), 1, "symmetric").item() == 0
    D = torch.tensor([[[1, 50], [1, 50], [1, 50], [1, 50]]])
    assert category_scores(D, torch.tensor([0, 0]), 1, "released").item() == 4
    assert category_scores(D, torch.tensor([0, 0]), 1, "symmetric").item() == 4  # min(4, 1 + 50)
    D = torch.tensor([[[1], [1], [1], [1]]])
    assert category_scores(D, torch.tensor([0]), 1, "released").item() == 4
    assert category_scores(D, torch.tensor([0]), 1, "symmetric").item() == 1   # min(4, 1): the variants differ


def test_bad_variant():
    with pytest.raises(ValueError, match="variant"):
        category_scores(torch.zeros(1, 1, 1), torch.zeros(1, dtype=torch.long), 1, "both")


def test_argmin_first_ties():
    D = torch.tensor([[3, 1, 1, 2], [0, 0, 0, 0]])
    assert argmin_first(D).tolist() == [1, 0]
    assert argmin_first(D, rank=torch.tensor([3, 2, 1, 0])).tolist() == [2, 3]
