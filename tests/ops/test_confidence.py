"""Tests of :mod:`bishtorch.ops.confidence` against the literal port of ``getPointProbability``."""

import numpy as np
import pytest
import torch

from bishtorch._reference.confidence import confidence_naive
from bishtorch._reference.hausdorff import row_distance_naive
from bishtorch._reference.slab_dp import slab_dp_backtrack_naive, slab_dp_naive
from bishtorch.ops.confidence import confidence_weights, penalty_map, slab_cost_matrix
from bishtorch.ops.slabs import HV, SlabsHV
from bishtorch.ops.transfer import pairs_to_tensor
from bishtorch.structures import Slabs
from bishtorch.testing.golden.transfer import slabs_from_npz


def _dict(s: Slabs, v):
    n = int(s.n[v])
    return dict(
        start=s.start[v, :n].tolist(),
        end=s.end[v, :n].tolist(),
        height=s.height[v, :n].tolist(),
        line=[s.line[v, k].cpu().numpy() for k in range(n)],
    )


def _random_slabs(rng, V, K, size, start0=False):
    n = torch.zeros(V, dtype=torch.long)
    st = torch.full((V, K), -1, dtype=torch.long)
    en, line = st.clone(), torch.zeros(V, K, size, dtype=torch.bool)
    for v in range(V):
        m = int(rng.integers(1, K + 1))
        cuts = np.sort(rng.choice(np.arange(1, size - 2), size=m, replace=False))
        if start0:
            cuts[0] = 0
        ends = np.append(cuts[1:] - 1, size - 2)
        n[v] = m
        st[v, :m], en[v, :m] = torch.as_tensor(cuts), torch.as_tensor(ends)
        for k in range(m):
            row = rng.random(size) < 0.5
            row[[0, -1]] = False
            row[int(rng.integers(1, size - 1))] = True
            line[v, k] = torch.as_tensor(row)
    h = torch.where(st >= 0, en - st + 1, -1)
    return Slabs(n, st, en, st.clone(), h, line)


def _pairs_and_costs(t: Slabs, d: Slabs):
    C = slab_cost_matrix(t, d)
    lists, costs = [], []
    for v in range(C.shape[0]):
        m, n = int(t.n[v]), int(d.n[v])
        lists.append(slab_dp_backtrack_naive(C[v].tolist(), m, n))
        costs.append(slab_dp_naive(C[v].tolist(), m, n))
    return lists, torch.tensor(costs)


def _case(seed, V=3, size=20, start0=False):
    rng = np.random.default_rng(seed)
    th, tv = _random_slabs(rng, V, 6, size, start0), _random_slabs(rng, V, 6, size)
    dh, dv = _random_slabs(rng, V, 4, size), _random_slabs(rng, V, 4, size)
    ph, ch = _pairs_and_costs(th, dh)
    pv, cv = _pairs_and_costs(tv, dv)
    return th, tv, dh, dv, ph, pv, ch, cv


class TestConfidenceWeights:
    @pytest.mark.parametrize("start0", [False, True])
    def test_matches_reference_random(self, device, start0):
        th, tv, dh, dv, ph, pv, ch, cv = _case(5, start0=start0)
        to = lambda s: Slabs(*(x.to(device) for x in s))  # noqa: E731
        got = confidence_weights(
            SlabsHV(to(th), to(tv)),
            SlabsHV(to(dh), to(dv)),
            HV(pairs_to_tensor(ph, device), pairs_to_tensor(pv, device)),
            HV(ch.to(device), cv.to(device)),
        )
        for v in range(3):
            P, w = confidence_naive(
                _dict(th, v),
                _dict(tv, v),
                _dict(dh, v),
                _dict(dv, v),
                ph[v],
                pv[v],
                int(ch[v]),
                int(cv[v]),
                size=20,
            )
            np.testing.assert_allclose(got.P[v].cpu().numpy(), P, rtol=0, atol=1e-4)
            np.testing.assert_allclose(got.w[v].cpu().numpy(), w, rtol=0, atol=1e-6)

    def test_start_zero_row_dropped(self):
        """A test slab with start = 0 would write row -1 in the C++; we drop that row (no wrap-around)."""
        th, tv, dh, dv, ph, pv, ch, cv = _case(6, V=1, start0=True)
        assert int(th.start[0, 0]) == 0
        Ph = penalty_map(th, dh, pairs_to_tensor(ph), ch, rotated=False)
        assert torch.isfinite(Ph).all()
        assert float(Ph[0, -1].abs().sum()) == 0.0  # nothing wrapped to the last row
        assert float(Ph[0, : int(th.end[0, 0])].abs().sum()) > 0  # rows 0 .. end-1 of slab 0 are written
        none = penalty_map(th, dh, pairs_to_tensor(ph)[:, :0], ch, rotated=False)  # 0-slab test: no pairs
        assert bool((none == 0).all())

    def test_matches_reference_golden(self, golden_root):
        d = np.load(golden_root / "transfer" / "transfer.npz")
        idx = np.array([0, 7])
        th, tv = slabs_from_npz(d, "test", "h", idx), slabs_from_npz(d, "test", "v", idx)
        dh, dv = slabs_from_npz(d, "data", "h", idx), slabs_from_npz(d, "data", "v", idx)
        ph, pv = torch.as_tensor(d["pairs_h"][idx]).long(), torch.as_tensor(d["pairs_v"][idx]).long()
        got = confidence_weights(
            SlabsHV(th, tv),
            SlabsHV(dh, dv),
            HV(ph, pv),
            HV(torch.as_tensor(d["cost_h"][idx]), torch.as_tensor(d["cost_v"][idx])),
        )
        for k, i in enumerate(idx):
            lh = [tuple(p) for p in d["pairs_h"][i][: d["pairs_h_len"][i]].tolist()]
            lv = [tuple(p) for p in d["pairs_v"][i][: d["pairs_v_len"][i]].tolist()]
            P, _ = confidence_naive(
                _dict(th, k),
                _dict(tv, k),
                _dict(dh, k),
                _dict(dv, k),
                lh,
                lv,
                int(d["cost_h"][i]),
                int(d["cost_v"][i]),
            )
            np.testing.assert_allclose(P, d["P"][i], rtol=0, atol=1e-3)
            np.testing.assert_allclose(got.P[k].numpy(), d["P"][i], rtol=0, atol=1e-3)
            np.testing.assert_allclose(got.w[k].numpy(), d["w"][i], rtol=0, atol=1e-5)

    def test_clean_is_uniform(self):
        th, tv, dh, dv, ph, pv, ch, cv = _case(7)
        c = confidence_weights(
            SlabsHV(th, tv), SlabsHV(dh, dv), HV(pairs_to_tensor(ph), pairs_to_tensor(pv)), HV(ch, cv), mode="clean"
        )
        assert c.w.shape == (3, 20, 20) and bool((c.w == 1).all()) and bool((c.P == 0).all())

    def test_batch_equals_loop(self):
        th, tv, dh, dv, ph, pv, ch, cv = _case(8)
        full = confidence_weights(
            SlabsHV(th, tv), SlabsHV(dh, dv), HV(pairs_to_tensor(ph), pairs_to_tensor(pv)), HV(ch, cv)
        )
        for v in range(3):

            def sel(s, v=v):
                return Slabs(*(x[v : v + 1] for x in s))

            one = confidence_weights(
                SlabsHV(sel(th), sel(tv)),
                SlabsHV(sel(dh), sel(dv)),
                HV(pairs_to_tensor([ph[v]]), pairs_to_tensor([pv[v]])),
                HV(ch[v : v + 1], cv[v : v + 1]),
            )
            assert torch.equal(one.P[0], full.P[v])

    def test_exception(self):
        th, tv, dh, dv, ph, pv, ch, cv = _case(9)
        with pytest.raises(ValueError):
            confidence_weights(
                SlabsHV(th, tv), SlabsHV(dh, dv), HV(pairs_to_tensor(ph), pairs_to_tensor(pv)), HV(ch, cv), mode="nope"
            )


def _edge_lines(rng, V, K, W):
    """Random lines with the edge cases: empty, border columns only, full, a single pixel."""
    lines = rng.random((V, K, W)) < rng.random((V, K, 1))
    lines[:, 0] = False
    lines[:, 1] = False
    lines[:, 1, [0, W - 1]] = True
    lines[:, 2, 1:-1] = True
    lines[:, 3] = False
    lines[:, 3, rng.integers(1, W - 1)] = True
    return lines


class TestSlabCostMatrix:
    @pytest.mark.parametrize("backend", ["torch", "numba"])
    def test_matches_reference(self, device, backend):
        rng = np.random.default_rng(12)
        V, Kt, Kd, W = 5, 6, 4, 20
        a, b = _edge_lines(rng, V, Kt, W), _edge_lines(rng, V, Kd, W)[:, ::-1]

        def slabs(lines):
            z = torch.zeros(lines.shape[:2], dtype=torch.long, device=device)
            return Slabs(z[:, 0] + lines.shape[1], z, z, z, z, torch.as_tensor(lines.copy(), device=device))

        got = slab_cost_matrix(slabs(a), slabs(b), backend)
        assert got.dtype == torch.long and got.device.type == device.type
        for v, i, j in np.ndindex(V, Kt, Kd):
            exp = row_distance_naive(a[v, i], b[v, j]) if a[v, i].any() and b[v, j].any() else 0
            assert int(got[v, i, j]) == exp, (v, i, j)

    def test_given_costs_change_nothing(self):
        th, tv, dh, dv, ph, pv, ch, cv = _case(13)
        args = (SlabsHV(th, tv), SlabsHV(dh, dv), HV(pairs_to_tensor(ph), pairs_to_tensor(pv)), HV(ch, cv))
        a = confidence_weights(*args)
        b = confidence_weights(*args, C=HV(slab_cost_matrix(th, dh), slab_cost_matrix(tv, dv)))
        assert torch.equal(a.P, b.P) and torch.equal(a.w, b.w)
