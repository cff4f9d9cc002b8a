"""Tests of :mod:`bishtorch.ops.graphcut`: energy never increases, exactness for 2 labels, expansion
optimality for 3 labels, against brute-force enumeration on tiny graphs."""

import itertools
import math

import numpy as np
import pytest
import torch

pytest.importorskip("maxflow")

from bishtorch.ops.graphcut import (  # noqa: E402,E501
    _expand,
    alpha_expansion,
    data_term,
    edges_from_knn,
    graphcut_labels,
    potts_energy,
)
from bishtorch.ops.smoothing import knn_graph  # noqa: E402


def _problem(seed, N, L, k=3):
    rng = np.random.default_rng(seed)
    pts = torch.as_tensor(rng.random((N, 3)))
    U = torch.as_tensor(rng.random((N, L)) * 2)
    g = knn_graph(pts, k)
    return U, g.idx, float(rng.uniform(0.2, 1.5))


def _brute(U, ei, ej, ew, lam):
    N, L = U.shape
    return min(
        potts_energy(np.array(lab), U, ei, ej, ew, lam) for lab in itertools.product(range(L), repeat=N)
    )


class TestAlphaExpansion:
    @pytest.mark.parametrize("seed", range(6))
    def test_two_labels_exact(self, seed):
        U, idx, lam = _problem(seed, 6, 2)
        ei, ej, ew = edges_from_knn(idx)
        lab = alpha_expansion(U, idx, lam)
        assert abs(potts_energy(lab, U, ei, ej, ew, lam) - _brute(U, ei, ej, ew, lam)) < 1e-9

    @pytest.mark.parametrize("seed", range(6))
    def test_three_labels(self, seed):
        U, idx, lam = _problem(seed, 5, 3)
        ei, ej, ew = edges_from_knn(idx)
        init = U.argmin(1)
        lab = alpha_expansion(U, idx, lam)
        e = potts_energy(lab, U, ei, ej, ew, lam)
        assert e <= potts_energy(init, U, ei, ej, ew, lam) + 1e-12  # never increases
        opt = _brute(U, ei, ej, ew, lam)
        assert opt - 1e-9 <= e <= 2 * opt + 1e-9  # Potts 2-approximation
        # local optimality: no expansion move (enumerated by brute force) lowers the energy
        x0 = lab.numpy()
        for alpha in range(3):
            for mask in itertools.product([0, 1], repeat=5):
                cand = np.where(np.array(mask, bool), alpha, x0)
                assert potts_energy(cand, U, ei, ej, ew, lam) >= e - 1e-9

    def test_expand_move_is_optimal(self):
        """One expansion equals the best of all 2^N moves towards alpha."""
        U, idx, lam = _problem(3, 6, 3)
        ei, ej, ew = edges_from_knn(idx)
        Un = U.numpy()
        lab = np.array([0, 1, 2, 0, 1, 2])
        for alpha in range(3):
            got = potts_energy(_expand(lab, alpha, Un, ei, ej, ew, lam), Un, ei, ej, ew, lam)
            best = min(
                potts_energy(np.where(np.array(m, bool), alpha, lab), Un, ei, ej, ew, lam)
                for m in itertools.product([0, 1], repeat=6)
            )
            assert abs(got - best) < 1e-9

    def test_graphcut_labels_on_two_clusters(self):
        g = torch.Generator().manual_seed(0)
        pts = torch.cat([torch.rand(20, 3, generator=g) * 0.1, torch.rand(20, 3, generator=g) * 0.1 + 5.0])
        votes = torch.zeros(40, 3)
        votes[:20, 0], votes[20:, 2] = 1.0, 1.0
        votes[:20, 1] = votes[20:, 1] = 0.2
        votes[7] = torch.tensor([0.4, 0.6, 0.0])  # one point of each cluster leans the wrong way
        votes[31] = torch.tensor([0.0, 0.6, 0.4])
        # without the pairwise term the cut is the per-point arg-max of the votes
        assert graphcut_labels(pts, votes, k=6, lam=0.0).tolist() == votes.argmax(1).tolist()
        # with it, the two dissenters follow their neighbours; the far-apart clusters keep their own labels
        want = [0] * 20 + [2] * 20
        assert graphcut_labels(pts, votes, k=6, lam=0.5).tolist() == want
        # no votes: a uniform data term, -log(1/L) for every label
        torch.testing.assert_close(data_term(torch.zeros(3, 4)), torch.full((3, 4), math.log(4.0), dtype=torch.float64))
