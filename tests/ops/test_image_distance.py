"""Tests of the image distance (spec section 6.5, invariants 13-17) and its slab cost matrices."""

import numpy as np
import pytest
import torch

from bishtorch._reference.hausdorff import row_distance_naive
from bishtorch._reference.slab_dp import slab_dp_naive
from bishtorch.ops.hausdorff import BIG
from bishtorch.ops.image_distance import image_distance, prepare_slabs, slab_costs
from bishtorch.ops.slab_dp import INF_COST
from bishtorch.ops.slabs import cut_slabs_hv
from bishtorch.structures import Slabs
from bishtorch.testing.samples import blob_batch, ellipse
from tests.ops.test_slabs import rect


def image_distance_naive(th: Slabs, tv: Slabs, bh: Slabs, bv: Slabs, mode="fidelity") -> np.ndarray:
    """``D [T, M]`` by plain loops: naive row distances, brute-force DP."""
    T, M = th.n.shape[0], bh.n.shape[0]
    D = np.zeros((T, M), dtype=np.int64)
    for t in range(T):
        for s in range(M):
            for a, b in ((th, bh), (tv, bv)):
                m, n = int(a.n[t]), int(b.n[s])
                C = [[row_distance_naive(a.line[t, i].numpy(), b.line[s, j].numpy()) for j in range(n)]
                     for i in range(m)]
                D[t, s] += slab_dp_naive(C, m, n, mode)
    return D


def hv(sil, K):
    return cut_slabs_hv(sil, K)


def distance(sil_t, sil_b, Kt=10, Kd=5, **kw):
    return image_distance(*hv(sil_t, Kt), *hv(sil_b, Kd), **kw)


class TestSlabCosts:
    def test_cardinality_and_padding(self, device):
        th, _ = hv(torch.from_numpy(blob_batch(3, 64, 64)).to(device), 10)
        bh, _ = hv(torch.from_numpy(blob_batch(4, 64, 64, seed=1)).to(device), 5)
        C = slab_costs(th, bh)
        assert C.shape == (3, 4, 10, 5) and C.dtype == torch.int32 and C.device.type == device.type
        pad = (torch.arange(10, device=device)[None, :, None] >= th.n[:, None, None].to(device))
        assert (C.permute(0, 2, 1, 3)[pad.expand(3, 10, 5)[:, :, None, :].expand(3, 10, 4, 5)] == BIG).all()

    def test_runs_equal_dense(self, device):
        sil = torch.from_numpy(blob_batch(6, 128, 128, seed=2)).to(device)
        th, tv = hv(sil[:3], 10)
        bh, bv = hv(sil[3:], 5)
        for t, b in ((th, bh), (tv, bv)):
            assert (slab_costs(t, b, "runs") == slab_costs(t, b, "dense")).all()

    def test_matches_reference(self):
        sil = blob_batch(5, 48, 48, seed=3)
        th, tv = hv(sil[:2], 10)
        bh, bv = hv(sil[2:], 5)
        C = slab_costs(th, bh)
        for t in range(2):
            for s in range(3):
                for i in range(int(th.n[t])):
                    for j in range(int(bh.n[s])):
                        assert int(C[t, s, i, j]) == row_distance_naive(th.line[t, i], bh.line[s, j])


def test_prepare_numba_equals_torch():
    """The numba preparation: the torch path's features, tables and look-ups (runs of every length, border
    columns, empty and padded lines)."""
    pytest.importorskip("numba")
    sil = np.concatenate([blob_batch(6, 64, 64, seed=12), rect(64, 64, (30, 34), (10, 50))[None]])
    sil[0, :, :3] = True                                          # runs touching the border
    sil[1, 20:40, ::3] = True                                     # 1-px runs
    for slabs in hv(sil, 10):
        slabs.line[2, 0] = False                                  # an empty line of a valid slab
        a, b = prepare_slabs(slabs, "torch"), prepare_slabs(slabs, "numba")
        for x, y in zip((a.valid, *a.feats, a.table, a.idx, a.row), (b.valid, *b.feats, b.table, b.idx, b.row),
                        strict=True):
            assert x.dtype == y.dtype and torch.equal(x, y)


class TestImageDistance:
    def test_smoke(self, device):
        sil = torch.from_numpy(blob_batch(4, 64, 64)).to(device)
        r = distance(sil[:2], sil[2:])
        assert r.D.shape == (2, 2) and r.D.dtype == torch.int64 and r.D.device.type == device.type
        assert (r.D == r.D_h + r.D_v).all()

    @pytest.mark.parametrize("mode", ["fidelity", "clean"])
    def test_matches_reference(self, mode):
        sil = blob_batch(7, 48, 48, seed=4)
        th, tv = hv(sil[:3], 10)
        bh, bv = hv(sil[3:], 5)
        r = image_distance(th, tv, bh, bv, mode)
        assert (r.D.numpy() == image_distance_naive(th, tv, bh, bv, mode)).all()

    def test_chunked_and_prepared_equal(self, device):
        sil = torch.from_numpy(blob_batch(12, 64, 64, seed=5)).to(device)
        th, tv = hv(sil[:3], 10)
        bh, bv = hv(sil[3:], 5)
        full = image_distance(th, tv, bh, bv)
        small = image_distance(th, tv, prepare_slabs(bh), prepare_slabs(bv), max_bytes=2000)
        dense = image_distance(th, tv, bh, bv, method="dense", max_bytes=50_000)
        assert all((a == b).all() and (a == c).all() for a, b, c in zip(full, small, dense, strict=True))

    @pytest.mark.parametrize("mode", ["fidelity", "clean"])
    def test_numba_dp_equals_torch(self, mode):
        """The numba kernels (run costs, slab DP) give the torch path's integers, with zero-slab images, slabs whose
        line is empty (cost BIG) and chunks."""
        pytest.importorskip("numba")
        sil = np.concatenate([blob_batch(8, 64, 64, seed=11), rect(64, 64, (30, 34), (10, 50))[None]])
        th, tv = hv(sil[[0, 1, 2, 8]], 10)
        bh, bv = hv(sil[3:], 5)
        th.line[0, 1], bh.line[2, 0] = False, False                # valid slabs with an empty line
        for max_bytes in (2**31, 3000):
            a = image_distance(th, tv, bh, bv, mode, max_bytes, backend="torch")
            b = image_distance(th, tv, bh, bv, mode, max_bytes, backend="numba")
            assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
        assert (b.D.numpy() == image_distance_naive(th, tv, bh, bv, mode)).all()

    def test_batch_equals_loop(self):
        sil = blob_batch(6, 64, 64, seed=6)
        D = distance(sil[:2], sil[2:]).D
        for t in range(2):
            for s in range(4):
                assert D[t, s] == distance(sil[t:t + 1], sil[2 + s:3 + s]).D[0, 0]

    def test_self_distance_zero(self):  # invariant 13
        sil = blob_batch(4, 96, 96, seed=7)
        for K in (5, 10):
            assert (distance(sil, sil, K, K).D.diagonal() == 0).all()

    def test_symmetric_for_equal_counts(self):  # invariant 14
        sil = blob_batch(8, 96, 96, seed=8)
        h, v = hv(sil, 5)
        D_h = image_distance(h, v, h, v).D_h
        same = h.n[:, None] == h.n[None, :]
        assert (D_h[same] == D_h.t()[same]).all()

    def test_shift(self):  # invariant 15 (ellipse, spec example)
        G = ellipse(256, 256, 128, 128, 30, 50)
        r = distance(G[None], np.roll(G, 5, 1)[None], 5, 5)
        assert (int(r.D_h), int(r.D_v)) == (15, 0)
        r = distance(G[None], np.roll(G, 7, 0)[None], 5, 5)
        assert (int(r.D_h), int(r.D_v)) == (0, 28)

    def test_vertical_stretch_free(self):  # invariant 16
        a = rect(128, 128, (20, 60), (30, 90))
        b = rect(128, 128, (10, 110), (30, 90))
        assert int(distance(a[None], b[None], 10, 5).D_h) == 0

    def test_transpose_swaps_directions(self):  # invariant 17
        sil = blob_batch(5, 64, 64, seed=9)
        r = distance(sil[:2], sil[2:])
        rt = distance(sil[:2].transpose(0, 2, 1), sil[2:].transpose(0, 2, 1))
        assert (r.D_h == rt.D_v).all() and (r.D_v == rt.D_h).all()

    def test_zero_slab_images(self):
        tiny = rect(64, 64, (30, 34), (10, 50))  # 4 rows: no h slabs, some v slabs
        big = blob_batch(1, 64, 64, seed=10)[0]
        r = distance(tiny[None], big[None])
        assert int(r.D_h) == 0  # test side without slabs costs 0 (released code)
        r = distance(big[None], tiny[None])
        assert int(r.D_h) == INF_COST and int(r.D) >= INF_COST  # bank side: never retrieved
