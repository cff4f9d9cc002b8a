import numpy as np
import pytest
import torch

from bishtorch.pipeline.prototypes import kmedoids, object_distance_matrix


def object_distance_matrix_naive(D, obj, O):
    D = np.asarray(D, dtype=np.float64)
    directed = np.zeros((O, O))
    for a in range(O):
        for b in range(O):
            directed[a, b] = sum(min(D[t, s] for s in range(len(obj)) if obj[s] == b)
                                 for t in range(len(obj)) if obj[t] == a)
    M = np.minimum(directed, directed.T)
    np.fill_diagonal(M, 0)
    return M


def test_object_distance_matches_naive():
    g = torch.Generator().manual_seed(0)
    obj = torch.tensor([0, 0, 1, 1, 1, 2, 2, 0])
    D = torch.randint(0, 100, (8, 8), generator=g)
    np.testing.assert_allclose(object_distance_matrix(D, obj, 3).numpy(),
                               object_distance_matrix_naive(D.numpy(), obj.numpy(), 3))


def test_kmedoids_two_clear_clusters():
    pts = np.array([0.0, 10, 20, 30, 1000, 1010, 1020])
    d = np.abs(pts[:, None] - pts[None, :])
    for seed in range(5):
        med = kmedoids(d, 2, seed=seed)
        assert sorted(med) in ([1, 5], [2, 5])  # a central member of each cluster (10 and 20 tie)
        assert kmedoids(d, 2, seed=seed) == med  # seeded


def test_kmedoids_fewer_objects_than_k():
    assert sorted(kmedoids(np.zeros((1, 1)), 2)) == [0]
    with pytest.raises(ValueError):
        kmedoids(np.zeros((0, 0)), 2)
