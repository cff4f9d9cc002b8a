"""Tests of :mod:`bishtorch.ops.smoothing` against the loop reference (spec 9, 12 item 20)."""

import numpy as np
import pytest
import torch

from bishtorch._reference.smoothing import smooth_labels_naive
from bishtorch.ops.smoothing import knn_graph, label_set, smooth_labels


def _case(seed, N=40, L=3):
    rng = np.random.default_rng(seed)
    pts = (rng.random((N, 3)) * 0.3).astype(np.float32)
    probs = np.zeros((N, L + 1))
    probs[:, :L] = rng.random((N, L)) * 1e-2
    probs[rng.random(N) < 0.2] = 0
    voted = probs.sum(1) > 0
    labels = np.where(voted, probs.argmax(1), rng.integers(0, L, N))
    labels[labels == L] = -1
    return pts, labels, probs, voted


class TestSmoothLabels:
    @pytest.mark.parametrize("mode", ["fidelity", "clean"])
    def test_matches_reference(self, device, mode):
        pts, labels, probs, voted = _case(20)
        t = lambda a: torch.as_tensor(a, device=device)  # noqa: E731
        got = smooth_labels(t(pts), t(labels), t(probs), t(voted), 3, mode=mode, k=8)
        votes = [{lab: probs[i, lab] for lab in range(3) if probs[i, lab] > 0} for i in range(len(labels))]
        ref = smooth_labels_naive(pts, labels, votes, voted, mode=mode, k=8)
        np.testing.assert_array_equal(got.cpu().numpy(), ref)

    def test_constant_is_fixed_point(self):
        """Spec 12 item 20 (first half)."""
        pts, _, probs, voted = _case(21)
        lab = torch.full((40,), 2)
        out = smooth_labels(
            torch.as_tensor(pts), lab, torch.as_tensor(probs), torch.as_tensor(voted), 3, "clean"
        )
        assert torch.equal(out, lab)

    def test_isolated_minority_flips(self):
        """Spec 12 item 20 (second half): one sweep flips a point surrounded by another label."""
        rng = np.random.default_rng(22)
        pts = torch.as_tensor(rng.normal(size=(60, 3)) * 0.05)
        lab = torch.zeros(60, dtype=torch.long)
        lab[0] = 1
        probs = torch.zeros(60, 3)
        probs[torch.arange(60), lab] = 1e-5
        out = smooth_labels(pts, lab, probs, torch.ones(60, dtype=torch.bool), 2)
        assert bool((out == 0).all())

    def test_knn_includes_self(self):
        pts = torch.rand(30, 3)
        g = knn_graph(pts, 50)
        assert g.idx.shape == (30, 30) and torch.equal(g.idx[:, 0], torch.arange(30))
        assert bool((g.d2[:, 1:] >= g.d2[:, :-1]).all())

    def test_label_set_order(self):
        assert label_set(torch.tensor([3, 1, 3, -1, 0, 1])).tolist() == [3, 1, -1, 0]


def test_knn_graph_kdtree_equals_brute_force():
    from bishtorch.ops.smoothing import knn_graph

    g = torch.Generator().manual_seed(3)
    pts = torch.rand(400, 3, generator=g, dtype=torch.float64)
    kd = knn_graph(pts, k=12)
    d2 = ((pts[:, None] - pts[None]) ** 2).sum(-1)
    val, ind = torch.topk(d2, 12, dim=1, largest=False, sorted=True)
    torch.testing.assert_close(kd.d2, val, rtol=1e-12, atol=1e-15)
    assert torch.equal(kd.idx, ind)                     # random points: no distance ties
    assert (kd.idx[:, 0] == torch.arange(400)).all()    # the point itself first
