"""Tests of :mod:`bishtorch.ops.transfer` against the literal reference and spec invariants."""

import numpy as np
import pytest
import torch

from bishtorch._reference.slab_dp import slab_dp_backtrack_naive
from bishtorch._reference.transfer import _nearest_naive, _spiral_naive, transfer_labels_naive
from bishtorch.ops.slabs import HV, SlabsHV
from bishtorch.ops.transfer import (
    PixelMap,
    fill_background,
    nearest_foreground_labels,
    pairs_to_tensor,
    pixel_map,
    transfer_labels,
)
from bishtorch.structures import Slabs
from bishtorch.testing.golden.transfer import slabs_from_npz


def _random_slabs(rng, size, K):
    """Contiguous random slabs inside [2, size-3] (as dict and padded arrays)."""
    n = int(rng.integers(1, K + 1))
    cuts = np.sort(rng.choice(np.arange(3, size - 3), size=n, replace=False))
    ends = np.append(cuts[1:] - 1, size - 3)
    starts = cuts
    return starts, ends


def _pack(starts_list, ends_list, K, W):
    V = len(starts_list)
    st = torch.full((V, K), -1, dtype=torch.long)
    en = st.clone()
    n = torch.zeros(V, dtype=torch.long)
    for v, (s, e) in enumerate(zip(starts_list, ends_list, strict=True)):
        n[v] = len(s)
        st[v, : len(s)] = torch.as_tensor(s)
        en[v, : len(e)] = torch.as_tensor(e)
    h = torch.where(st >= 0, en - st + 1, -1)
    return Slabs(n, st, en, st.clone(), h, torch.zeros(V, K, W, dtype=torch.bool))


def _random_pairs(rng, m, n):
    """A random DP back-track pair list (code's order) for an m x n random cost matrix."""
    C = rng.integers(0, 5, size=(m, n))
    return slab_dp_backtrack_naive(C.tolist(), m, n)


def _random_case(rng, V=3, size=24, Kt=5, Kd=3):
    tsil = rng.random((V, size, size)) < 0.6
    dlab = np.where(rng.random((V, size, size)) < 0.4, rng.integers(0, 4, (V, size, size)), -1)
    dlab[:, 0, 0] = 1  # every image has foreground
    ts, te, ds, de, vs, ve, ws, we, ph, pv = ([] for _ in range(10))
    for _ in range(V):
        for S, E, K in ((ts, te, Kt), (ds, de, Kd), (vs, ve, Kt), (ws, we, Kd)):
            s, e = _random_slabs(rng, size, K)
            S.append(s)
            E.append(e)
        ph.append(_random_pairs(rng, len(ts[-1]), len(ds[-1])))
        pv.append(_random_pairs(rng, len(vs[-1]), len(ws[-1])))
    th, dh = _pack(ts, te, Kt, size), _pack(ds, de, Kd, size)
    tv, dv = _pack(vs, ve, Kt, size), _pack(ws, we, Kd, size)
    return tsil, dlab, th, tv, dh, dv, ph, pv


def _as_dict(s: Slabs, v):
    n = int(s.n[v])
    return dict(start=s.start[v, :n].tolist(), end=s.end[v, :n].tolist())


class TestTransferLabels:
    @pytest.mark.parametrize("backend", ["torch", "numba"])
    @pytest.mark.parametrize("mode", ["fidelity", "clean"])
    def test_matches_reference_random(self, device, mode, backend):
        rng = np.random.default_rng(1)
        tsil, dlab, th, tv, dh, dv, ph, pv = _random_case(rng)
        to = lambda s: Slabs(*(t.to(device) for t in s))  # noqa: E731
        pm = pixel_map(
            SlabsHV(to(th), to(tv)),
            SlabsHV(to(dh), to(dv)),
            HV(pairs_to_tensor(ph, device), pairs_to_tensor(pv, device)),
            24,
            24,
        )
        got = transfer_labels(
            torch.as_tensor(tsil, device=device), torch.as_tensor(dlab, device=device), pm, mode, backend=backend
        )
        assert got.dtype == torch.long and got.device.type == device.type
        for v in range(tsil.shape[0]):
            ref = transfer_labels_naive(
                tsil[v],
                dlab[v],
                _as_dict(th, v),
                _as_dict(tv, v),
                _as_dict(dh, v),
                _as_dict(dv, v),
                ph[v],
                pv[v],
                mode,
            )
            np.testing.assert_array_equal(got[v].cpu().numpy(), ref)

    def test_matches_reference_golden(self, golden_root):
        d = np.load(golden_root / "transfer" / "transfer.npz")
        idx = np.argsort(d["n_white_start"])[:2]  # the two cheapest for the slow reference
        th, tv = slabs_from_npz(d, "test", "h", idx), slabs_from_npz(d, "test", "v", idx)
        dh, dv = slabs_from_npz(d, "data", "h", idx), slabs_from_npz(d, "data", "v", idx)
        ph, pv = torch.as_tensor(d["pairs_h"][idx]).long(), torch.as_tensor(d["pairs_v"][idx]).long()
        pm = pixel_map(SlabsHV(th, tv), SlabsHV(dh, dv), HV(ph, pv), 256, 256)
        got = transfer_labels(torch.as_tensor(d["test_sil"][idx]), torch.as_tensor(d["data_lab"][idx]).long(), pm)
        for k, i in enumerate(idx):
            lh = [tuple(p) for p in d["pairs_h"][i][: d["pairs_h_len"][i]].tolist()]
            lv = [tuple(p) for p in d["pairs_v"][i][: d["pairs_v_len"][i]].tolist()]
            ref = transfer_labels_naive(
                d["test_sil"][i],
                d["data_lab"][i],
                _as_dict(th, k),
                _as_dict(tv, k),
                _as_dict(dh, k),
                _as_dict(dv, k),
                lh,
                lv,
            )
            np.testing.assert_array_equal(got[k].numpy(), ref)
            np.testing.assert_array_equal(ref, d["result_lab"][i])

    def test_batch_equals_loop(self):
        rng = np.random.default_rng(2)
        tsil, dlab, th, tv, dh, dv, ph, pv = _random_case(rng, V=4)
        pm = pixel_map(SlabsHV(th, tv), SlabsHV(dh, dv), HV(pairs_to_tensor(ph), pairs_to_tensor(pv)), 24, 24)
        full = transfer_labels(torch.as_tensor(tsil), torch.as_tensor(dlab), pm)
        for v in range(4):

            def sel(s, v=v):
                return Slabs(*(t[v : v + 1] for t in s))

            pm1 = pixel_map(
                SlabsHV(sel(th), sel(tv)),
                SlabsHV(sel(dh), sel(dv)),
                HV(pairs_to_tensor([ph[v]]), pairs_to_tensor([pv[v]])),
                24,
                24,
            )
            one = transfer_labels(torch.as_tensor(tsil[v : v + 1]), torch.as_tensor(dlab[v : v + 1]), pm1)
            assert torch.equal(one[0], full[v])

    def test_self_transfer_is_identity(self):
        """Spec 12 item 18: an image transferred to itself with the same slabs and the identity map."""
        H = W = 40
        lab = np.full((H, W), -1)
        lab[5:30, 8:20] = 0
        lab[12:35, 20:33] = 1
        lab[20:25, 12:16] = -1  # a hole
        sil = torch.as_tensor(lab >= 0)[None]
        s, e = [np.array([4, 12, 20, 25, 30])], [np.array([11, 19, 24, 29, 35])]
        sc, ec = [np.array([7, 12, 20, 27])], [np.array([11, 19, 26, 33])]
        h, v = _pack(s, e, 5, W), _pack(sc, ec, 5, W)
        ph = pairs_to_tensor([[(4, 4), (3, 3), (2, 2), (1, 1), (0, 0)]])
        pv = pairs_to_tensor([[(3, 3), (2, 2), (1, 1), (0, 0)]])
        pm = pixel_map(SlabsHV(h, v), SlabsHV(h, v), HV(ph, pv), H, W)
        out = transfer_labels(sil, torch.as_tensor(lab)[None], pm)[0]
        covered = (pm.rowmap[0][:, None] >= 0) & (pm.colmap[0][None, :] >= 0)
        assert torch.equal(pm.rowmap[0][4:36], torch.arange(4, 36))
        assert torch.equal(out[covered], torch.as_tensor(lab)[covered])

    def test_spiral_skips_out_of_image(self):
        """Defined behaviour: candidates outside the image are skipped (the C++ reads past its buffer)."""
        lab = torch.full((1, 16, 16), -1)
        lab[0, 0, 8] = 3
        got = fill_background(lab, torch.tensor([0]), torch.tensor([15]), torch.tensor([8]), "fidelity")
        assert got.tolist() == [3]
        empty = torch.full((1, 8, 8), -1)
        assert fill_background(empty, torch.tensor([0]), torch.tensor([4]), torch.tensor([4])).tolist() == [-1]

    def test_nearest_fill_matches_brute_force(self):
        rng = np.random.default_rng(3)
        lab = np.where(rng.random((2, 20, 20)) < 0.03, rng.integers(0, 5, (2, 20, 20)), -1)
        lab[:, 10, 10] = 2
        got = nearest_foreground_labels(torch.as_tensor(lab)).numpy()
        for v in range(2):
            for i in range(20):
                for j in range(20):
                    exp = lab[v, i, j] if lab[v, i, j] >= 0 else _nearest_naive(lab[v], i, j)
                    assert got[v, i, j] == exp

    def test_degenerate_pairs_later_block_wins(self):
        """Degenerate DP (m < n): test slab 0 is listed with (0, n-m) and then (0, 0); the later block wins."""
        t = _pack([np.array([2, 10])], [np.array([9, 19])], 3, 24)
        d = _pack([np.array([1, 6, 12])], [np.array([5, 11, 20])], 3, 24)
        pairs = slab_dp_backtrack_naive([[1, 2, 3], [4, 5, 6]], 2, 3)
        assert pairs == [(1, 2), (0, 1), (0, 0)]
        pm = pixel_map(SlabsHV(t, t), SlabsHV(d, d), HV(pairs_to_tensor([pairs]), pairs_to_tensor([pairs])), 24, 24)
        r = pm.rowmap[0]
        assert bool(((r[2:10] >= 1) & (r[2:10] <= 5)).all())  # dataset slab 0, not slab 1
        assert bool(((r[10:20] >= 12) & (r[10:20] <= 20)).all())
        assert bool((r[:2] == -1).all() and (r[20:] == -1).all())


def _map_naive(sil, lab, rowmap, colmap, mode):
    """Per-pixel reference for a given pixel map: the mapped label, else the twin's fill from the mapped cell."""
    fill = _spiral_naive if mode == "fidelity" else _nearest_naive
    V, H, W = sil.shape
    out = np.full((V, H, W), -1, np.int64)
    for v, i, j in zip(*np.nonzero(sil), strict=True):
        ii, jj = int(rowmap[v, i]), int(colmap[v, j])
        if ii < 0 or jj < 0:
            continue
        inside = ii < lab.shape[1] and jj < lab.shape[2]
        out[v, i, j] = lab[v, ii, jj] if inside and lab[v, ii, jj] >= 0 else fill(lab[v], ii, jj)
    return out


@pytest.mark.parametrize("backend", ["torch", "numba"])
@pytest.mark.parametrize("mode", ["fidelity", "clean"])
def test_edge_cases_match_reference(device, mode, backend):
    """Empty and single-pixel silhouettes, border-touching images, a dataset image without foreground, maps that
    land one row / column past the image (float rounding) or are uncovered."""
    rng = np.random.default_rng(7)
    V, H, W = 6, 12, 10
    sil = rng.random((V, H, W)) < 0.5
    sil[0] = False  # empty test silhouette
    sil[1] = False
    sil[1, 0, W - 1] = True  # a single pixel in a corner
    sil[2] = True  # the whole image, touching every border
    lab = np.where(rng.random((V, H, W)) < 0.15, rng.integers(0, 3, (V, H, W)), -1)
    lab[3] = -1  # dataset image without foreground
    lab[4, :, 0] = 2  # foreground on the border columns / rows only
    lab[4, H - 1, :] = 1
    lab[5, 0, 0] = 0
    rowmap = rng.integers(-1, H + 1, (V, H))  # -1 = uncovered, H = past the image
    colmap = rng.integers(-1, W + 1, (V, W))
    t = lambda a: torch.as_tensor(a, device=device)  # noqa: E731
    got = transfer_labels(t(sil), t(lab).to(torch.int8), PixelMap(t(rowmap), t(colmap)), mode, backend=backend)
    np.testing.assert_array_equal(got.cpu().numpy(), _map_naive(sil, lab, rowmap, colmap, mode))
    if mode == "clean":
        filled = nearest_foreground_labels(t(lab))
        again = transfer_labels(t(sil), t(lab), PixelMap(t(rowmap), t(colmap)), mode, filled, backend=backend)
        assert torch.equal(again, got)


@pytest.mark.parametrize("backend", ["torch", "numba"])
@pytest.mark.parametrize("mode", ["fidelity", "clean"])
def test_fill_background_matches_reference(device, mode, backend):
    rng = np.random.default_rng(8)
    lab = np.where(rng.random((3, 9, 11)) < 0.05, rng.integers(0, 4, (3, 9, 11)), -1)
    lab[0, 4, 5] = 1
    lab[1] = -1  # no foreground: -1
    lab[2, 0, 10] = 3
    view, ii, jj = rng.integers(0, 3, 300), rng.integers(-1, 10, 300), rng.integers(-1, 12, 300)  # some off-image
    inside = (ii >= 0) & (ii < 9) & (jj >= 0) & (jj < 11)
    bg = ~inside | (lab[view, ii.clip(0, 8), jj.clip(0, 10)] < 0)  # the fill is defined for background cells
    view, ii, jj = view[bg], ii[bg], jj[bg]
    t = lambda a: torch.as_tensor(a, device=device)  # noqa: E731
    got = fill_background(t(lab), t(view), t(ii), t(jj), mode, backend)
    fill = _spiral_naive if mode == "fidelity" else _nearest_naive
    assert got.tolist() == [fill(lab[v], i, j) for v, i, j in zip(view, ii, jj, strict=True)]
