"""Tests of slab cutting (spec section 5, invariants 6-9; fidelity quirks pinned)."""

import numpy as np
import pytest
import torch

from bishtorch._reference.slabs import cut_slabs_naive
from bishtorch.ops.slabs import cut_slabs, cut_slabs_hv
from bishtorch.testing.samples import blob_batch


def fuzz_image(rng: np.random.Generator, H: int = 40, W: int = 36) -> np.ndarray:
    """Adversarial silhouette: stacked 1-3 row bars with 0-3 empty rows between, dots and noise
    (exercises absent-key zeros, clamped neighbours and merges into merged nodes)."""
    m = np.zeros((H, W), dtype=bool)
    y = int(rng.integers(0, 4))
    while y < H:
        h = int(rng.integers(1, 4))
        if rng.random() < 0.3:
            m[y:y + h] = rng.random((min(h, H - y), W)) < 0.3
        else:
            s, e = sorted(rng.integers(0, W, 2))
            m[y:y + h, s:e + 1] = True
        y += h + int(rng.integers(0, 4))
    return m


def as_list(s, i=None) -> list[tuple[int, int, int]]:
    pick = (lambda x: x) if i is None else (lambda x: x[i])
    n = int(pick(s.n))
    return list(zip(pick(s.start)[:n].tolist(), pick(s.end)[:n].tolist(), pick(s.rep)[:n].tolist(),
                    strict=True))


def rect(H, W, rows, cols):
    m = np.zeros((H, W), dtype=bool)
    m[rows[0]:rows[1], cols[0]:cols[1]] = True
    return m


class TestCutSlabs:
    def test_smoke(self, device):
        sil = torch.from_numpy(blob_batch(2, 64, 64)).to(device)
        s = cut_slabs(sil, 5)
        assert s.n.shape == (2,) and s.start.shape == (2, 5) and s.line.shape == (2, 5, 64)
        assert s.n.device.type == device.type and s.start.dtype == torch.int64 and s.line.dtype == torch.bool

    def test_cardinality_leading_dims(self):
        sil = blob_batch(6, 48, 40).reshape(2, 3, 48, 40)
        h, v = cut_slabs_hv(sil, 4)
        assert h.start.shape == (2, 3, 4) and v.line.shape == (2, 3, 4, 48) and h.n.shape == (2, 3)

    def test_exception(self):
        with pytest.raises(ValueError):
            cut_slabs(np.zeros((8, 8), dtype=bool), 5, mode="nope")

    @pytest.mark.parametrize("K", [2, 5, 10])
    def test_matches_reference(self, K):
        sil = blob_batch(6, 40, 36, seed=K)
        s = cut_slabs(sil, K)
        for i in range(len(sil)):
            assert as_list(s, i) == cut_slabs_naive(sil[i], K)

    @pytest.mark.parametrize("K", [1, 3, 5, 10])
    def test_matches_reference_fuzz(self, K):
        rng = np.random.default_rng(100 + K)
        sil = np.stack([fuzz_image(rng) for _ in range(12)])
        s = cut_slabs(sil, K)
        for i in range(len(sil)):
            assert as_list(s, i) == cut_slabs_naive(sil[i], K)

    def test_batch_equals_loop(self):
        sil = blob_batch(5, 64, 64, seed=3)
        s = cut_slabs(sil, 5)
        for i in range(len(sil)):
            one = cut_slabs(sil[i], 5)
            for a, b in zip(s, one, strict=True):
                assert (a[i] == b).all()

    @pytest.mark.parametrize("mode", ["fidelity", "clean"])
    def test_slabs_disjoint_ordered(self, mode):  # invariant 6
        sil = blob_batch(8, 96, 96, seed=4)
        for K in (5, 10):
            s = cut_slabs(sil, K, mode)
            for i in range(len(sil)):
                rows = np.flatnonzero(sil[i, :, 1:-1].any(1))
                sl = as_list(s, i)
                assert len(sl) <= K
                for (_, e0, _), (s1, _, _) in zip(sl, sl[1:], strict=False):
                    assert e0 < s1
                assert (s.start[i, len(sl):] == -1).all() and not s.line[i, len(sl):].any()
                for st, e, r in sl:
                    assert rows[0] <= st <= r <= e <= rows[-1] and sil[i, r, 1:-1].any()
                if mode == "clean" and len(rows):  # clean covers every non-empty row
                    cover = np.zeros(96, dtype=bool)
                    for st, e, _ in sl:
                        cover[st:e + 1] = True
                    assert cover[rows].all()

    def test_lines_are_rep_rows(self):
        sil = blob_batch(3, 64, 64, seed=5)
        h, v = cut_slabs_hv(sil, 5)
        for i in range(3):
            for k in range(int(h.n[i])):
                exp = sil[i, int(h.rep[i, k])].copy()
                exp[0] = exp[-1] = False
                assert (h.line[i, k].numpy() == exp).all()
            for k in range(int(v.n[i])):
                exp = sil[i, :, int(v.rep[i, k])].copy()
                exp[0] = exp[-1] = False
                assert (v.line[i, k].numpy() == exp).all()
            assert (h.height[i, :int(h.n[i])] == h.end[i, :int(h.n[i])] - h.start[i, :int(h.n[i])] + 1).all()

    def test_stacked_rectangles_boundary(self):  # invariant 7
        # two blocks of identical rows (rows 20-49 narrow, 50-109 wide): the merge joins each block into one slab
        # and cuts exactly at the boundary, whatever K allows; an equal split of rows 20-109 would cut at 65
        m = rect(128, 128, (20, 50), (40, 80)) | rect(128, 128, (50, 110), (20, 100))
        for K in (2, 3, 5):
            for backend in ("numba", "python"):
                assert as_list(cut_slabs(m, K, backend=backend)) == [(20, 49, 34), (50, 109, 79)], (K, backend)

    def test_hole_starts_slab(self):  # invariant 8
        # a hole in rows 60-79 makes three blocks of identical rows: three slabs, cut at the hole's first and
        # last row + 1 (an equal split into 5 would start at 20, 38, 56, 74, 92)
        m = rect(128, 128, (20, 110), (30, 100))
        m[60:80, 55:75] = False
        for K in (3, 5):
            for backend in ("numba", "python"):
                want = [(20, 59, 39), (60, 79, 69), (80, 109, 94)]
                assert as_list(cut_slabs(m, K, backend=backend)) == want, (K, backend)

    def test_shift_and_flip_invariance(self):  # invariant 9
        sil = blob_batch(4, 96, 96, seed=6)  # margin 6 px
        s = [as_list(cut_slabs(x, 5)) for x in sil]
        for i, x in enumerate(sil):
            assert as_list(cut_slabs(np.roll(x, 4, 1), 5)) == s[i]
            assert as_list(cut_slabs(x[:, ::-1].copy(), 5)) == s[i]
            shifted = [(a + 3, b + 3, c + 3) for a, b, c in s[i]]
            assert as_list(cut_slabs(np.roll(x, 3, 0), 5)) == shifted

    def test_fidelity_quirks(self):
        # a rectangle of rows 22..72 (golden syn_rect0): the last node merges into itself in the
        # post-merge and rows 69..72 leave every slab
        assert as_list(cut_slabs(rect(256, 256, (22, 73), (30, 90)), 5)) == [(22, 68, 45)]
        # at most 8 rows: zero slabs; a 1-row shape has no node at all
        assert int(cut_slabs(rect(64, 64, (10, 18), (5, 50)), 5).n) == 0
        assert int(cut_slabs(rect(64, 64, (10, 11), (5, 50)), 5).n) == 0
        assert int(cut_slabs(np.zeros((64, 64), dtype=bool), 5).n) == 0

    def test_clean_mode_keeps_something(self):
        for m in (rect(64, 64, (10, 18), (5, 50)), rect(64, 64, (10, 11), (5, 50))):
            s = cut_slabs(m, 5, mode="clean")
            assert int(s.n) == 1
        assert as_list(cut_slabs(rect(256, 256, (22, 73), (30, 90)), 5, mode="clean"))[0][:2] == (22, 72)

    def test_device_roundtrip(self, device):
        sil = blob_batch(2, 64, 64, seed=7)
        a = cut_slabs(torch.from_numpy(sil).to(device), 5)
        b = cut_slabs(sil, 5)
        assert all((x.cpu() == y).all() for x, y in zip(a, b, strict=True))


def test_prepare_consecutive_distances_equal_torch():
    """The run-based consecutive-row distances of the fast path equal the dense torch ones."""
    from bishtorch.ops._slab_rows import _prepare
    from bishtorch.ops.hausdorff import RowFeatures, feature_distance, row_features

    sil = blob_batch(3, 64, 64, seed=11)
    sil[0, 20:23] = False  # empty rows
    sil[1, 30:40, 25:27] = False  # holes: multi-run rows
    f = row_features(torch.from_numpy(sil))
    d = feature_distance(RowFeatures(*(x[:, 1:] for x in f)), RowFeatures(*(x[:, :-1] for x in f))).numpy()
    fg = f.fg.numpy()
    for i, (img, _, keys, kval) in enumerate(_prepare(fg)):
        assert keys == [r for r in range(1, 64) if fg[i, r].any() and fg[i, r - 1].any()]
        for r, v in zip(keys, kval, strict=True):
            assert (v if v >= 0 else img.dist(r - 1, r)) == d[i, r - 1]


# ----------------------------------------------------------------------------------------------------
# Randomised cross-checks of the fast path (run-based distances, heap pick, inlined fidelity merge)
# ----------------------------------------------------------------------------------------------------


def random_silhouette(rng: np.random.Generator, H: int, W: int) -> np.ndarray:
    """Adversarial silhouette of one of 9 kinds: blobs with holes, stacked bars with gaps, rectangles
    with holes, components side by side, 1-3 row shapes, noise, comb / staircase, ragged blob with
    empty rows, dots and lines touching the borders."""
    m = np.zeros((H, W), dtype=bool)
    kind = int(rng.integers(0, 9))
    y, x = np.mgrid[:H, :W]
    if kind == 0:  # blobs: union of ellipses minus holes
        for _ in range(int(rng.integers(1, 4))):
            m |= (((y - rng.uniform(0, H)) / rng.uniform(1, 2 + H / 2)) ** 2
                  + ((x - rng.uniform(0, W)) / rng.uniform(1, 2 + W / 2)) ** 2) <= 1
        for _ in range(int(rng.integers(0, 3))):
            m &= ~((((y - rng.uniform(0, H)) / rng.uniform(1, 1 + H / 5)) ** 2
                    + ((x - rng.uniform(0, W)) / rng.uniform(1, 1 + W / 5)) ** 2) <= 1)
    elif kind == 1:  # stacked bars of 1-6 rows with 0-4 empty rows between
        r = int(rng.integers(0, 3))
        while r < H:
            h = int(rng.integers(1, 7))
            s, e = sorted(rng.integers(0, W, 2).tolist())
            m[r:r + h, s:e + 1] = True
            r += h + int(rng.integers(0, 5))
    elif kind == 2:  # rectangle with rectangular holes
        m[int(rng.integers(0, H // 3)):int(rng.integers(2 * H // 3, H + 1)),
          int(rng.integers(0, W // 3)):int(rng.integers(2 * W // 3, W + 1))] = True
        for _ in range(int(rng.integers(1, 4))):
            r0, c0 = int(rng.integers(0, H)), int(rng.integers(0, W))
            m[r0:r0 + int(rng.integers(1, H // 3 + 2)), c0:c0 + int(rng.integers(1, W // 3 + 2))] = False
    elif kind == 3:  # components side by side and stacked (legs, handles)
        for _ in range(int(rng.integers(2, 6))):
            r0, c0 = int(rng.integers(0, H)), int(rng.integers(0, W))
            m[r0:r0 + int(rng.integers(1, H // 2 + 2)), c0:c0 + int(rng.integers(1, 6))] = True
    elif kind == 4:  # 1-3 row shape, maybe with gaps
        r0 = int(rng.integers(0, H - 2))
        m[r0:r0 + int(rng.integers(1, 4))] = rng.random((1, W)) < rng.uniform(0.3, 1.0)
    elif kind == 5:  # noise of random density
        m = rng.random((H, W)) < rng.uniform(0.02, 0.95)
    elif kind == 6:  # comb / staircase
        step = int(rng.integers(1, 5))
        for r in range(H):
            m[r, : (r // step) % W + 1] = True
        m[:, :: int(rng.integers(2, 6))] &= rng.random() < 0.5
    elif kind == 7:  # noisy blob: ragged boundary, sparse rows
        m = (((y - H / 2) / (H / 3)) ** 2 + ((x - W / 2) / (W / 3)) ** 2) <= 1
        m ^= rng.random((H, W)) < 0.1
        m[rng.random(H) < 0.2] = False
    else:  # a few dots and thin lines, touching the borders
        for _ in range(int(rng.integers(1, 8))):
            m[int(rng.integers(0, H)), int(rng.integers(0, W))] = True
        m[:, int(rng.integers(0, W))] = rng.random() < 0.5
        m[int(rng.integers(0, H))] = rng.random() < 0.5
    return m



def random_set(seed: int, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [random_silhouette(rng, int(rng.integers(3, 49)), int(rng.integers(3, 41))) for _ in range(n)]


def runs_of(row: np.ndarray) -> tuple[list[int], list[int]]:
    d = np.diff(np.concatenate([[0], row.astype(int), [0]]))
    return np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist()


@pytest.mark.parametrize("W", [3, 8, 13, 40, 256, 300])
def test_row_distance_matches_naive(W):
    """Run-based row distance (single-run closed form, single vs multi, aligned, general) vs brute force."""
    from bishtorch._reference.hausdorff import row_distance_naive
    from bishtorch.ops._slab_rows import _Image

    rng = np.random.default_rng(W)
    for _ in range(400 if W < 100 else 150):
        rows = []
        for _ in range(2):
            if rng.random() < 0.4:
                m = rng.random(W) < rng.uniform(0.05, 0.95)
            else:
                m = np.zeros(W, dtype=bool)
                for _ in range(int(rng.integers(1, 5))):
                    s = int(rng.integers(0, W))
                    m[s:s + int(rng.integers(1, max(2, W // 3)))] = True
            m[0] = m[-1] = False
            if not m.any():
                m[int(rng.integers(1, W - 1))] = True
            rows.append(m)
        if rng.random() < 0.4:  # a perturbed copy: same run count, small shifts
            m = rows[0].copy()
            m[int(rng.integers(1, W - 1))] ^= True
            if m.any():
                rows[1] = m
        (Sa, Ea), (Sb, Eb) = runs_of(rows[0]), runs_of(rows[1])
        img = _Image(2, W, [Sa, Sb], [Ea, Eb], [True, True], [0, 1])
        ref = row_distance_naive(rows[0], rows[1])
        assert img.dist(0, 1) == ref and img.dist(1, 0) == ref


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_matches_naive(seed):
    """Fast fidelity cut == the literal port on random and adversarial silhouettes, both directions."""
    sils = random_set(seed, 100)
    for K in (5, 10):
        for i, x in enumerate(sils):
            h, v = cut_slabs_hv(x, K)
            assert as_list(h) == cut_slabs_naive(x, K), (seed, i, K, "h")
            assert as_list(v) == cut_slabs_naive(x.T, K), (seed, i, K, "v")


def test_numba_equals_generic():
    """The numba kernel equals the Python path's generic agglomeration (:func:`_cut_image`), in both modes, on
    render-like 256 x 256 silhouettes and on the random set, K in 1, 5, 10."""
    pytest.importorskip("numba")
    from bishtorch.ops._slab_merge import _cut_image
    from bishtorch.ops._slab_rows import _prepare
    from bishtorch.ops.slabs import _cut_numba

    sils = list(blob_batch(6, seed=21)) + random_set(4, 80)
    for x in sils:
        for y in (x, x.T):
            fg = np.ascontiguousarray(y, dtype=bool)[None].copy()
            fg[..., 0] = fg[..., -1] = False
            for K in (1, 5, 10):
                for mode in ("fidelity", "clean"):
                    n, se, _ = _cut_numba(fg, K, mode, 8)
                    fast = [tuple(t) for t in se[0, :, :int(n[0])].T.tolist()]
                    (img, consec, _, _), = _prepare(fg)
                    assert fast == _cut_image(img, consec, K, mode == "clean", 8), (mode, K)


# sha256 (first 16 hex digits) of the clean-mode slabs of random_set(2024, 300), both directions,
# as computed by the previous (numpy distance transform, argmin) implementation
CLEAN_DIGESTS = {5: "c87d943d2bdd5ad3", 10: "acd7571f33a1e4f6"}


@pytest.mark.parametrize("K", [5, 10])
def test_clean_mode_regression(K):
    import hashlib

    out = []
    for x in random_set(2024, 300):
        for y in (x, x.T.copy()):
            s = cut_slabs(y, K, mode="clean")
            sl = as_list(s)
            out.append(sl)
            rows = np.flatnonzero(y[:, 1:-1].any(1))
            assert (len(sl) >= 1) == (len(rows) >= 1) and len(sl) <= K
            cover = np.zeros(y.shape[0], dtype=bool)
            for k, (st, e, r) in enumerate(sl):
                assert st <= r <= e and y[r, 1:-1].any() and (k + 1 == len(sl) or e < sl[k + 1][0])
                cover[st:e + 1] = True
            assert cover[rows].all()
    assert hashlib.sha256(repr(out).encode()).hexdigest()[:16] == CLEAN_DIGESTS[K]


def test_gc_state_restored():
    import gc

    sil = blob_batch(2, 32, 32, seed=1)
    assert gc.isenabled()
    cut_slabs(sil, 5)
    assert gc.isenabled()
    gc.disable()
    try:
        cut_slabs(sil, 5)
        assert not gc.isenabled()
    finally:
        gc.enable()


# ----------------------------------------------------------------------------------------------------
# Backends: the numba kernel and the Python path give the same slabs (and the naive twin's)
# ----------------------------------------------------------------------------------------------------

BACKENDS = ["numba", "python"]


def _all_lists(s) -> list[list[tuple[int, int, int]]]:
    return [as_list(s, i) for i in range(s.n.shape[0])]


@pytest.mark.parametrize("mode", ["fidelity", "clean"])
@pytest.mark.parametrize("seed", [5, 6])
def test_numba_equals_python(mode, seed):
    """Random and adversarial silhouettes (seeded; ``hypothesis`` is not a dependency), both directions,
    K in 1, 5, 10: the numba kernel and the Python path agree field by field."""
    pytest.importorskip("numba")
    sils = random_set(seed, 150)
    for x in sils + list(blob_batch(4, 128, 128, seed=seed)):
        for K in (1, 5, 10):
            a = cut_slabs_hv(x, K, mode, backend="numba")
            b = cut_slabs_hv(x, K, mode, backend="python")
            for sa, sb in zip(a, b, strict=True):
                assert all(torch.equal(p, q) for p, q in zip(sa, sb, strict=True)), (seed, K, x.shape)


def test_numba_batch_matches_naive():
    """One batched numba call over render-like images equals the naive twin image by image."""
    pytest.importorskip("numba")
    sil = blob_batch(6, 96, 96, seed=31)
    for K in (5, 10):
        h, v = cut_slabs_hv(sil, K, backend="numba")
        for i in range(len(sil)):
            assert as_list(h, i) == cut_slabs_naive(sil[i], K)
            assert as_list(v, i) == cut_slabs_naive(sil[i].T, K)


@pytest.mark.parametrize("backend", BACKENDS)
def test_golden_slabs_per_backend(golden_root, backend):
    """Every image of the golden ``slabs`` set, K = 5 and 10, h and v, with each backend."""
    if backend == "numba":
        pytest.importorskip("numba")
    from bishtorch.testing.golden.slabs import slab_mismatch, slabs_from_npz

    path = golden_root / "slabs" / "slabs.npz"
    if not path.is_file():
        pytest.skip(f"no {path}")
    z = np.load(path)
    sil = z["sil"]
    for K in (5, 10):
        for d, img in (("h", sil), ("v", sil.transpose(0, 2, 1))):
            bad = slab_mismatch(cut_slabs(img, K, backend=backend), slabs_from_npz(z, f"K{K}", d))
            assert not bad.any(), f"K={K} {d}: {z['names'][bad]}"


def test_backend_exception():
    with pytest.raises(ValueError):
        cut_slabs(np.zeros((8, 8), dtype=bool), 5, backend="nope")


def test_naive_precision_exception():
    with pytest.raises(ValueError):
        cut_slabs_naive(np.zeros((8, 8), dtype=bool), 5, precision="half")


def test_float32_persistence_is_the_float32_product():
    """The Python path's float32 persistence is numpy's float32 ``sqrt(w) * d`` for every weight of a
    256-row image and every distance up to 255 (the exact double product rounded once)."""
    from bishtorch.ops._slab_merge import _sqrt_table, persistence

    sq = _sqrt_table(256, True)
    for w in range(258):
        ref = np.sqrt(np.float32(w)) * np.arange(256, dtype=np.float32)
        got = np.array([persistence(sq[w], d, True) for d in range(256)])
        assert (got == ref.astype(np.float64)).all(), w


# ----------------------------------------------------------------------------------------------------
# Float32 persistences: the two PSB cuts where comparing doubles disagrees with the released code
# ----------------------------------------------------------------------------------------------------


def _psb_view(psb_root, psb_id: int, view: int) -> np.ndarray:
    """Silhouette ``[256, 256]`` of one view of a PSB model as the segmenter benchmark renders it (3,000
    surface samples, 0.15 m half-diagonal, 40 views of Pi1). Computed here from the archive, never stored."""
    from bishtorch.data.dataset import ObjectDataset
    from bishtorch.data.psb import PSBDataset
    from bishtorch.data.surfels import SurfelCfg
    from bishtorch.pipeline.render import RenderCfg, render_views
    from bishtorch.pipeline.views import ViewsCfg
    from bishtorch.structures import CloudBatch

    meshes = PSBDataset(psb_root).load(ids=[psb_id])
    ds = ObjectDataset(meshes, SurfelCfg(method="sample", num_points=3000, half_diagonal_m=0.15, radius_rule="knn"))
    r = render_views(CloudBatch.from_clouds([ds.cloud(0)]), ViewsCfg(), RenderCfg())
    return (r.index[0, view] >= 0).numpy()


@pytest.mark.data
@pytest.mark.parametrize("psb_id, view, direction", [(170, 18, "h"), (132, 31, "v")], ids=["Teddy_170", "Octopus_132"])
def test_float32_persistences_psb(psb_root, psb_id, view, direction):
    """Teddy_170 view 18 (h) and Octopus_132 view 31 (v): run side by side with the released C++ on 1,960 PSB
    renders, these were the 2 of 4,080 cuts where double-precision persistences disagreed with it; a float32
    naive twin reproduces both. Here: the cut depends on the precision (float32 and double differ), and every
    backend cuts as the float32 twin."""
    sil = _psb_view(psb_root, psb_id, view)
    img = sil if direction == "h" else np.ascontiguousarray(sil.T)
    f32 = cut_slabs_naive(img, 5)
    assert f32 != cut_slabs_naive(img, 5, precision="float64")
    for backend in BACKENDS:
        assert as_list(cut_slabs(img, 5, backend=backend)) == f32, backend
    hv = cut_slabs_hv(sil, 5)
    assert as_list(hv.h if direction == "h" else hv.v) == f32
