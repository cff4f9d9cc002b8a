"""Tests of the slab-mapping DP (spec section 6.2/6.3, invariants 10-12)."""

import itertools

import numpy as np
import pytest
import torch

from bishtorch._reference.slab_dp import slab_dp_backtrack_naive, slab_dp_naive
from bishtorch.ops.slab_dp import INF_COST, slab_dp, slab_dp_backtrack, slab_dp_backtrack_batch


def random_costs(rng, shape, high=60):
    return torch.from_numpy(rng.integers(0, high, shape))


class TestSlabDP:
    def test_smoke(self, device):
        C = torch.tensor([[1, 5], [2, 1], [4, 3]], device=device)
        out = slab_dp(C, 3, 2)
        assert out.dtype == torch.int64 and out.device.type == device.type and int(out) == 5

    def test_exception(self):
        with pytest.raises(ValueError):
            slab_dp(torch.zeros(2, 2), 2, 2, mode="bogus")

    @pytest.mark.parametrize("high", [3, 60])  # small range: many ties
    def test_matches_reference(self, high):  # invariants 10 and 12
        rng = np.random.default_rng(high)
        C = random_costs(rng, (10, 5), high)
        for m, n in itertools.product(range(1, 11), range(1, 6)):
            assert int(slab_dp(C, m, n)) == slab_dp_naive(C.tolist(), m, n), (m, n)
            assert slab_dp_backtrack(C, m, n) == slab_dp_backtrack_naive(C.tolist(), m, n), (m, n)

    def test_batch_equals_loop(self, device):
        rng = np.random.default_rng(1)
        C = random_costs(rng, (4, 3, 10, 5)).to(device)
        m = torch.from_numpy(rng.integers(0, 11, (4, 3))).to(device)
        n = torch.from_numpy(rng.integers(0, 6, (4, 3))).to(device)
        for mode in ("fidelity", "clean"):
            out = slab_dp(C, m, n, mode)
            for a, b in itertools.product(range(4), range(3)):
                ref = slab_dp_naive(C[a, b].tolist(), int(m[a, b]), int(n[a, b]), mode)
                assert int(out[a, b]) == ref

    def test_identity_when_equal_counts(self):  # invariant 11
        rng = np.random.default_rng(2)
        C = random_costs(rng, (6, 6))
        for k in range(1, 7):
            assert int(slab_dp(C, k, k)) == int(C[:k, :k].trace())
            exp = [(i, i) for i in range(k - 1, 0, -1)] + [(0, 0)] if k > 1 else [(0, 0), (0, 0)]
            assert slab_dp_backtrack(C, k, k) == exp

    def test_fewer_test_slabs_quirk(self):  # invariant 12 and the pair list of spec 6.3
        rng = np.random.default_rng(3)
        C = random_costs(rng, (10, 5))
        for m, n in ((2, 4), (3, 5), (1, 3), (4, 5)):
            assert int(slab_dp(C, m, n)) == sum(int(C[k, k + n - m]) for k in range(1, m))
            assert slab_dp_backtrack(C, m, n) == [(k, k + n - m) for k in range(m - 1, 0, -1)] + \
                [(0, n - m), (0, 0)]
            assert int(slab_dp(C, m, n, mode="clean")) == INF_COST

    def test_pairs_special_cases(self):
        C = torch.tensor([[7]])
        assert slab_dp_backtrack(C, 1, 1) == [(0, 0), (0, 0)]
        assert slab_dp_backtrack(C, 0, 1) == []

    def test_zero_slabs(self):
        C = torch.zeros(3, 2, dtype=torch.long)
        assert int(slab_dp(C, 0, 2)) == 0  # test side: cost 0 (released code)
        assert int(slab_dp(C, 2, 0)) == INF_COST  # bank side: undefined there
        assert int(slab_dp(C, 0, 0, mode="clean")) == 0 and int(slab_dp(C, 0, 2, mode="clean")) == INF_COST

    def test_ties_keep_bank_slab(self):
        C = torch.tensor([[0, 0], [0, 0], [0, 0], [0, 0]])
        assert slab_dp_backtrack(C, 4, 2) == [(3, 1), (2, 1), (1, 1), (0, 0)]


class TestBacktrackBatch:
    @pytest.mark.parametrize("high", [2, 3, 60])  # small ranges: many ties
    def test_matches_reference(self, device, high):
        rng = np.random.default_rng(10 + high)
        C = random_costs(rng, (3, 40, 10, 5), high).to(device)
        m = torch.from_numpy(rng.integers(0, 11, (3, 40))).to(device)  # m = 0, m < n, m = n = 1 all occur
        n = torch.from_numpy(rng.integers(0, 6, (3, 40))).to(device)
        got = slab_dp_backtrack_batch(C, m, n)
        assert torch.equal(got, slab_dp_backtrack_batch(C, m, n, "torch"))      # the numba kernel on CPU
        refs = [[slab_dp_backtrack_naive(C[a, b].tolist(), int(m[a, b]), int(n[a, b])) for b in range(40)]
                for a in range(3)]
        assert got.shape == (3, 40, max(len(r) for rr in refs for r in rr), 2) and got.device.type == device.type
        for a, b in itertools.product(range(3), range(40)):
            ref = refs[a][b]
            assert got[a, b, : len(ref)].tolist() == [list(p) for p in ref], (a, b)
            assert bool((got[a, b, len(ref):] == -1).all())

    @pytest.mark.parametrize("backend", ["torch", "numba"])
    def test_empty(self, backend):
        if backend == "numba":
            pytest.importorskip("numba")
        assert slab_dp_backtrack_batch(torch.zeros(2, 3, 2, dtype=torch.long), 0, 2, backend).tolist() == [
            [[-1, -1]]] * 2
        assert slab_dp_backtrack_batch(torch.zeros(2, 0, 5, dtype=torch.long), 0, 0, backend).shape == (2, 1, 2)
        assert slab_dp_backtrack_batch(torch.zeros(0, 4, 5, dtype=torch.long), 1, 1, backend).shape == (0, 1, 2)


@pytest.mark.parametrize("C,want", [
    # T[1][0] = 5 = T[1][1]: the tie at (2, 1) keeps bank slab 1 (step to (1, 1)), not the diagonal to (1, 0)
    ([[0, 9], [5, 5], [7, 3]], [(2, 1), (1, 1), (0, 0)]),
    # no tie (T[1][0] = 4 < T[1][1] = 5): the walk leaves the bank slab
    ([[0, 9], [4, 5], [7, 3]], [(2, 1), (1, 0), (0, 0)]),
    # two ties in a row (m = 4, n = 2): both keep bank slab 1
    ([[0, 9], [5, 5], [0, 0], [7, 3]], [(3, 1), (2, 1), (1, 1), (0, 0)]),
])
def test_backtrack_tie_order_pinned(C, want):
    """Spec section 6.2: on a tie ``T[i-1][j] == T[i-1][j-1]`` the released code's back-pointer keeps the same
    dataset slab ``(i-1, j)``; pinned on constructed tables (the batched walk and the naive twin)."""
    C = torch.tensor(C)
    m, n = C.shape
    assert slab_dp_backtrack(C, m, n) == want == slab_dp_backtrack_naive(C.tolist(), m, n)
    assert int(slab_dp(C, m, n)) == slab_dp_naive(C.tolist(), m, n)
