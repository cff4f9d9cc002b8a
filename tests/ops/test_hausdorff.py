"""Tests of the 1-D bi-class Hausdorff distance (spec section 4, invariants 1-5)."""

import numpy as np
import pytest
import torch

from bishtorch._reference.hausdorff import row_distance_naive
from bishtorch.ops.hausdorff import (
    BIG,
    distance_transform_1d,
    pairwise_row_distance,
    pairwise_row_distance_runs,
    row_distance,
    row_features,
)


def random_rows(n: int, W: int, rng: np.random.Generator) -> np.ndarray:
    """``[n, W]`` bool rows with varied run structure (1-px runs and holes, sparse, dense, empty-free)."""
    out = np.zeros((n, W), dtype=bool)
    for i in range(n):
        kind = i % 4
        if kind == 0:  # a few runs
            for _ in range(rng.integers(1, 5)):
                s = rng.integers(0, W - 1)
                out[i, s:s + rng.integers(1, W // 3)] = True
        elif kind == 1:  # sparse pixels
            out[i] = rng.random(W) < 0.1
        elif kind == 2:  # one run with 1-px holes
            s, e = sorted(rng.integers(0, W, 2))
            out[i, s:e + 1] = True
            out[i, rng.integers(0, W, 3)] = False
        else:  # dense noise
            out[i] = rng.random(W) < 0.6
        if not out[i, 1:-1].any():
            out[i, rng.integers(1, W - 1)] = True
    return out


def run_row(W: int, s: int, e: int) -> torch.Tensor:
    r = torch.zeros(W, dtype=torch.bool)
    r[s:e + 1] = True
    return r


class TestRowDistance:
    def test_smoke(self, device):
        a = run_row(64, 10, 30).to(device)
        d = row_distance(a, a)
        assert d.device.type == device.type and d.dtype == torch.int32 and int(d) == 0

    def test_hole_topology(self, device):  # invariant 4
        a = run_row(256, 10, 30).to(device)
        b = a.clone()
        b[19:22] = False
        assert int(row_distance(a, b)) == 11

    @pytest.mark.parametrize("t", [-7, -1, 0, 3, 20])
    def test_shifted_run(self, device, t):  # invariant 3
        a, b = run_row(128, 40, 60), run_row(128, 40 + t, 60 + t)
        assert int(row_distance(a.to(device), b.to(device))) == abs(t)

    def test_empty_is_big(self, device):
        a = torch.zeros(32, dtype=torch.bool, device=device)
        b = run_row(32, 3, 5).to(device)
        a_border = a.clone()
        a_border[0] = a_border[-1] = True  # border columns never count
        assert row_distance(a, b).item() == BIG
        assert row_distance(a_border, b).item() == BIG

    def test_matches_reference(self, device):  # invariant 5
        rng = np.random.default_rng(1)
        for W in (8, 33, 256):
            A, B = random_rows(24, W, rng), random_rows(24, W, rng)
            got = row_distance(torch.from_numpy(A).to(device), torch.from_numpy(B).to(device)).cpu()
            exp = [row_distance_naive(a, b) for a, b in zip(A, B, strict=True)]
            assert got.tolist() == exp

    def test_metric_properties(self):  # invariant 1
        rng = np.random.default_rng(2)
        R = torch.from_numpy(random_rows(30, 64, rng))
        f = row_features(R)
        D = pairwise_row_distance(f, f)
        assert (D.diagonal() == 0).all() and (D == D.t()).all()
        assert (D[:, None, :] <= D[:, :, None] + D[None, :, :]).all()  # d(i,k) <= d(i,j) + d(j,k)

    def test_shift_and_reflection_invariance(self):  # invariant 2
        rng = np.random.default_rng(3)
        A = random_rows(20, 64, rng)
        B = random_rows(20, 64, rng)
        for X in (A, B):  # room to shift without clipping
            X[:, :8] = X[:, -8:] = False
        A[:, 10], B[:, 12] = True, True
        d = row_distance(torch.from_numpy(A), torch.from_numpy(B))
        for t in (-5, 3):
            As, Bs = np.roll(A, t, 1), np.roll(B, t, 1)
            assert (row_distance(torch.from_numpy(As), torch.from_numpy(Bs)) == d).all()
        Af, Bf = (torch.from_numpy(X[:, ::-1].copy()) for X in (A, B))
        assert (row_distance(Af, Bf) == d).all()

    def test_batch_broadcast(self, device):
        rng = np.random.default_rng(4)
        A = torch.from_numpy(random_rows(6, 40, rng)).to(device)
        B = torch.from_numpy(random_rows(5, 40, rng)).to(device)
        D = row_distance(A[:, None], B[None])  # [6, 5]
        loop = torch.stack([torch.stack([row_distance(a, b) for b in B]) for a in A])
        assert D.shape == (6, 5) and (D == loop).all()

    def test_runs_equal_dense(self, device):
        rng = np.random.default_rng(5)
        A = torch.from_numpy(random_rows(37, 256, rng)).to(device)
        B = torch.from_numpy(random_rows(23, 256, rng)).to(device)
        B[3] = False  # an empty row
        fa, fb = row_features(A), row_features(B)
        dense = pairwise_row_distance(fa, fb)
        runs = pairwise_row_distance_runs(fa, fb, max_bytes=4096)  # forces chunking
        assert (dense == runs).all() and (dense[:, 3] == BIG).all()


def test_distance_transform_1d(device):
    rng = np.random.default_rng(6)
    M = rng.random((10, 50)) < 0.2
    M[0] = False
    dt = distance_transform_1d(torch.from_numpy(M).to(device)).cpu().numpy()
    for m, row in zip(M, dt, strict=True):
        cols = np.flatnonzero(m)
        exp = [BIG] * 50 if not len(cols) else [int(np.abs(cols - x).min()) for x in range(50)]
        assert row.tolist() == exp
