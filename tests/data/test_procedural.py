"""Tests of the procedural part-labelled object generator."""

import hashlib

import numpy as np
import pytest
import trimesh

from bishtorch.data.procedural import CATEGORIES, RD_PROPORTIONS, _stable_seed, make_dataset, make_object

SEEDS = (0, 1, 2, 3, 11)
SIZE = {"cup": (2, 0.08, 0.11), "jug": (2, 0.18, 0.26), "hammer": (0, 0.25, 0.35), "fourleg": (0, 0.15, 0.25)}
CASES = [(c, s) for c in CATEGORIES for s in SEEDS]
_CACHE: dict = {}


def obj(cat, seed):
    if (cat, seed) not in _CACHE:
        _CACHE[cat, seed] = make_object(cat, seed)
    return _CACHE[cat, seed]


def part(m, name) -> trimesh.Trimesh:
    k = m.label_names.index(name)
    return trimesh.Trimesh(m.vertices, m.faces[m.face_labels == k], process=False)


def whole(m) -> trimesh.Trimesh:
    return trimesh.Trimesh(m.vertices, m.faces, process=False)


def digest(m) -> str:
    h = hashlib.sha256()
    for a in (m.vertices, m.faces, m.face_labels):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def test_constants():
    assert CATEGORIES == {"jug": ("body", "handle", "cap"), "cup": ("body", "handle"),
                          "hammer": ("handle", "head"), "fourleg": ("torso", "legs", "head")}
    assert RD_PROPORTIONS == {"jug": 10, "hammer": 7, "fourleg": 8, "cup": 9}
    assert sum(RD_PROPORTIONS.values()) == 34


def test_unknown_category():
    with pytest.raises(ValueError):
        make_object("teapot", 0)


@pytest.mark.parametrize("cat,seed", CASES)
def test_structure_and_quality(cat, seed):
    m = obj(cat, seed)
    V, F, L = m.vertices, m.faces, m.face_labels
    assert m.category == cat and m.label_names == CATEGORIES[cat]
    assert V.dtype == np.float64 and V.ndim == 2 and V.shape[1] == 3
    assert F.dtype == np.int64 and F.shape[1] == 3 and L.dtype == np.int64 and L.shape == (len(F),)
    assert np.isfinite(V).all()
    assert F.min() >= 0 and F.max() < len(V)
    assert L.min() >= 0 and L.max() < len(m.label_names)
    assert 2000 <= len(F) <= 9000
    tm = whole(m)
    assert tm.area_faces.min() > 1e-9  # no degenerate faces (m^2)
    assert np.degrees(tm.face_angles.min()) > 2.0  # no slivers
    # Every part present with a reasonable share of the area.
    share = np.bincount(L, weights=tm.area_faces, minlength=len(m.label_names)) / tm.area
    assert share.min() >= 0.03, share


@pytest.mark.parametrize("cat,seed", CASES)
def test_parts_closed_and_outward(cat, seed):
    m = obj(cat, seed)
    for name in m.label_names:
        p = part(m, name)
        assert p.is_watertight and p.is_winding_consistent, name
        for body in p.split(only_watertight=False):
            assert body.volume > 0, name  # outward normals


@pytest.mark.parametrize("cat,seed", CASES)
def test_frame_and_size(cat, seed):
    m = obj(cat, seed)
    lo, hi = m.vertices.min(0), m.vertices.max(0)
    assert abs(lo[2]) < 1e-12
    np.testing.assert_allclose(0.5 * (lo[:2] + hi[:2]), 0.0, atol=1e-12)
    axis, smin, smax = SIZE[cat]
    assert smin - 1e-9 <= hi[axis] - lo[axis] <= smax + 1e-9


def test_determinism_and_variation():
    for cat in CATEGORIES:
        a, b = make_object(cat, 5), make_object(cat, 5)
        assert digest(a) == digest(b)
        assert len({digest(obj(cat, s)) for s in SEEDS}) == len(SEEDS)
        ext = np.array([np.ptp(obj(cat, s).vertices, 0) for s in SEEDS])
        assert (ext.std(0) > 1e-3).any()  # proportions vary


def test_make_dataset():
    ds = make_dataset(["cup", "hammer"], per_category=3, seed=7)
    assert [o.name for o in ds] == ["cup_0000", "cup_0001", "cup_0002", "hammer_0000", "hammer_0001",
                                    "hammer_0002"]
    assert [digest(o) for o in ds] == [digest(o) for o in make_dataset(["cup", "hammer"], 3, seed=7)]
    other = make_dataset(["cup"], per_category=1, seed=8)
    assert digest(other[0]) != digest(ds[0])
    full = make_dataset(per_category=RD_PROPORTIONS)
    assert len(full) == 34 and {o.category for o in full} == set(CATEGORIES)
    assert len({o.name for o in full}) == 34


def test_seeds_stable_across_processes():
    # crc32 + SeedSequence, no salted hash(): these values must not change between runs or processes.
    assert _stable_seed(0, "cup", 3) == 2495827050282279582
    assert _stable_seed("jug", 5) == 702043429011523889


@pytest.mark.parametrize("cat,seed", [(c, s) for c in ("cup", "jug") for s in SEEDS])
def test_handle_is_a_finger_loop(cat, seed):
    m = obj(cat, seed)
    tm, body, handle = whole(m), part(m, "body"), part(m, "handle")
    hv = handle.vertices[np.unique(handle.faces)]
    bv = body.vertices[np.unique(body.faces)]
    # Handle on the +x side, in the x-z plane.
    assert hv[:, 0].mean() > bv[:, 0].mean() and abs(hv[:, 1].mean()) < 1e-3
    zm = 0.5 * (hv[:, 2].min() + hv[:, 2].max())
    x_in = hv[np.abs(hv[:, 2] - zm) < 0.004, 0].min()
    x_body = bv[np.abs(bv[:, 2] - zm) < 0.006, 0].max()
    assert x_in - x_body >= 0.012  # a finger fits between body and handle
    xp = 0.5 * (x_in + x_body)
    # A 1 cm thick probe along y through the opening touches nothing.
    g = np.linspace(-0.005, 0.005, 7)
    dx, dz = np.meshgrid(g, g)
    keep = dx**2 + dz**2 <= 0.005**2
    origins = np.stack([xp + dx[keep], np.full(keep.sum(), -0.5), zm + dz[keep]], -1)
    dirs = np.tile([0.0, 1.0, 0.0], (len(origins), 1))
    assert not tm.ray.intersects_any(origins, dirs).any()
    # ... and the opening is closed all round: handle above, below and outside, body inside.
    o = np.tile([xp, 0.0, zm], (4, 1))
    d = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 0, -1.0], [-1.0, 0, 0]])
    tri = tm.ray.intersects_first(o, d)
    assert (tri >= 0).all()
    assert list(m.face_labels[tri]) == [1, 1, 1, 0]
    # The handle is not buried in the body.
    assert body.contains(hv).mean() < 0.15


def test_cup_open_and_upright():
    for s in SEEDS:
        m = obj("cup", s)
        tm, body = whole(m), part(m, "body")
        bv = body.vertices[np.unique(body.faces)]
        cx = 0.5 * (bv[:, 0].min() + bv[:, 0].max())
        H = m.vertices[:, 2].max()
        tri = tm.ray.intersects_first([[cx, 0.0, H + 0.05]], [[0.0, 0.0, -1.0]])
        loc, _, _ = tm.ray.intersects_location([[cx, 0.0, H + 0.05]], [[0.0, 0.0, -1.0]])
        assert tri[0] >= 0 and loc[:, 2].max() < 0.2 * H  # looks into the cup down to its bottom


def test_jug_upright():
    for s in SEEDS:
        m = obj("jug", s)
        cap, body = part(m, "cap"), part(m, "body")
        assert np.isclose(cap.vertices[np.unique(cap.faces), 2].max(), m.vertices[:, 2].max())
        assert cap.center_mass[2] > 0.7 * m.vertices[:, 2].max() > body.center_mass[2]
        assert body.contains([[body.center_mass[0], 0.0, 0.5 * body.center_mass[2]]]).all()


def test_hammer_orientation():
    for s in SEEDS:
        m = obj("hammer", s)
        hd, hl = part(m, "head"), part(m, "handle")
        hdv, hlv = hd.vertices[np.unique(hd.faces)], hl.vertices[np.unique(hl.faces)]
        assert hdv[:, 0].mean() > hlv[:, 0].mean() + 0.1  # head at +x
        c = hlv - hlv.mean(0)
        axis = np.linalg.svd(c, full_matrices=False)[2][0]
        assert abs(axis[0]) > 0.99  # handle along x (lying, slightly tilted to rest)
        ext = np.ptp(hdv, 0)
        assert ext[1] > 1.5 * ext[0] and ext[1] > 1.5 * ext[2]  # head long axis along y
        assert np.ptp(m.vertices[:, 2]) < 0.06
        assert hl.contains(hdv).mean() < 0.1 and hd.contains(hlv).mean() < 0.1


def test_fourleg_standing():
    for s in SEEDS:
        m = obj("fourleg", s)
        torso, legs, head = part(m, "torso"), part(m, "legs"), part(m, "head")
        comps = legs.split(only_watertight=False)
        assert len(comps) == 4
        assert all(c.vertices[np.unique(c.faces), 2].min() < 1e-3 for c in comps)
        tv = torso.vertices[np.unique(torso.faces)]
        assert tv[:, 2].min() > 0.015  # torso off the ground
        feet = np.array([c.vertices[np.unique(c.faces)].mean(0) for c in comps])
        rel = np.sign(feet[:, :2] - torso.center_mass[:2])
        assert {tuple(r) for r in rel} == {(1, 1), (1, -1), (-1, 1), (-1, -1)}  # one leg per corner
        assert head.center_mass[0] > torso.center_mass[0] + 0.03  # head at +x
        assert head.center_mass[2] > torso.center_mass[2]
        lv = legs.vertices[np.unique(legs.faces)]
        assert torso.contains(lv).mean() < 0.3
