"""Tests of :mod:`bishtorch.ops.votes` against the per-point dictionary reference (spec 8.3, 12 item 21)."""

import numpy as np
import pytest
import torch

from bishtorch._reference.votes import vote_labels_naive
from bishtorch.ops.votes import accumulate_votes, argmax_votes, fill_unvoted, vote_labels


def _case(seed, V=3, H=6, W=7, N=25, L=3, integer_w=False):
    rng = np.random.default_rng(seed)
    index = np.where(rng.random((V, H, W)) < 0.7, rng.integers(0, N - 3, (V, H, W)), -1)  # last 3 unvoted
    labels = np.where(index >= 0, rng.integers(-1, L, (V, H, W)), -1)
    w = np.ones((V, H, W), np.float32) if integer_w else rng.random((V, H, W)).astype(np.float32)
    pts = rng.random((N, 3)).astype(np.float32)
    order = rng.permutation(V)
    return pts, index, labels, w, order


class TestVoteLabels:
    @pytest.mark.parametrize("backend", ["torch", "numba"])
    @pytest.mark.parametrize("mode", ["fidelity", "clean"])
    @pytest.mark.parametrize("integer_w", [False, True])
    def test_matches_reference(self, device, mode, integer_w, backend):
        pts, index, labels, w, order = _case(10, integer_w=integer_w)
        t = lambda a: torch.as_tensor(a, device=device)  # noqa: E731
        got, v, voted = vote_labels(t(pts), t(index), t(labels), t(w), 3, t(order), mode, backend)
        ref, ref_voted, ref_votes = vote_labels_naive(pts, index, labels, w, order, mode)
        np.testing.assert_array_equal(voted.cpu().numpy(), ref_voted)
        np.testing.assert_array_equal(got.cpu().numpy(), ref)
        for k in range(pts.shape[0]):
            for lab, x in ref_votes[k].items():
                assert abs(float(v.votes[k, lab if lab >= 0 else 3]) - x) < 1e-12

    def test_one_vote_per_pixel_and_sum(self):
        """Spec 12 item 21: every foreground pixel votes once; the votes sum to the weights."""
        pts, index, labels, w, order = _case(11)
        v = accumulate_votes(torch.as_tensor(index), torch.as_tensor(labels), torch.as_tensor(w), 25, 3)
        assert int(v.count.sum()) == int((index >= 0).sum())
        assert abs(float(v.total) - float(w[index >= 0].astype(np.float64).sum())) < 1e-9
        assert abs(float(v.votes.sum()) - 1.0) < 1e-12

    def test_tie_goes_to_first_voted(self):
        index = torch.tensor([[[0, 0]], [[0, -1]]])  # [V=2, 1, 2]
        labels = torch.tensor([[[2, 1]], [[1, -1]]])
        w = torch.tensor([[[2.0, 1.0]], [[1.0, 1.0]]])
        v = accumulate_votes(index, labels, w, 1, 3, order=torch.tensor([1, 0]))
        lab, voted = argmax_votes(v)
        assert lab.tolist() == [1] and voted.tolist() == [True]  # label 1 voted first (view 1 comes first)
        v = accumulate_votes(index, labels, w, 1, 3, order=torch.tensor([0, 1]))
        assert argmax_votes(v)[0].tolist() == [2]

    def test_fill_unvoted_nearest(self):
        pts = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0.9, 0, 0], [0.1, 0, 0]])
        lab = torch.tensor([5, 7, -3, -3])
        out = fill_unvoted(pts, lab, torch.tensor([True, True, False, False]))
        assert out.tolist() == [5, 7, 7, 5]

    def test_white_class(self):
        index = torch.tensor([[[0, 0, 0]]])
        labels = torch.tensor([[[-1, -1, 1]]])
        w = torch.ones(1, 1, 3)
        assert argmax_votes(accumulate_votes(index, labels, w, 1, 2, mode="fidelity"))[0].tolist() == [-1]
        assert argmax_votes(accumulate_votes(index, labels, w, 1, 2, mode="clean"))[0].tolist() == [1]

    @pytest.mark.parametrize("mode", ["fidelity", "clean"])
    def test_backends_agree_exactly(self, mode):
        """Same float64 sums (pixel order), counts, first-vote times and normaliser, also without any vote."""
        pts, index, labels, w, order = _case(12, V=5, H=30, W=40, N=200)
        for idx in (index, np.full_like(index, -1)):
            a, b = (accumulate_votes(torch.as_tensor(idx), torch.as_tensor(labels), torch.as_tensor(w), 200, 3,
                                     torch.as_tensor(order), mode, backend) for backend in ("torch", "numba"))
            for x, y in zip(a, b, strict=True):
                assert x.dtype == y.dtype and torch.equal(x, y)


def test_nearest_index_kdtree_equals_brute_force_with_ties():
    from bishtorch.ops.votes import _nearest_brute, nearest_index

    g = torch.Generator().manual_seed(3)
    for ref, query in [
        (torch.rand(500, 3, generator=g), torch.rand(300, 3, generator=g)),
        # integer grids: many exact ties, duplicates and zero distances
        (torch.randint(0, 4, (400, 3), generator=g).float(), torch.randint(0, 4, (200, 3), generator=g).float()),
        (torch.randint(0, 3, (50, 3), generator=g).float() * 0.5, torch.rand(100, 3, generator=g)),
    ]:
        assert torch.equal(nearest_index(query, ref), _nearest_brute(query, ref, 64))
