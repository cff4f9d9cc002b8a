import numpy as np
import pytest
import torch
import trimesh

from bishtorch.data.cache import SurfelCache
from bishtorch.data.surfels import (
    SurfelCfg,
    estimate_normals,
    estimate_surfel_radii,
    mesh_to_surfels,
    vertex_labels_by_majority,
)
from bishtorch.structures import LabeledMesh


def box_mesh() -> LabeledMesh:
    tm = trimesh.creation.box(extents=(2.0, 1.0, 0.5)).subdivide()  # no face straddles x = 0
    labels = (tm.triangles_center[:, 0] > 0).astype(np.int64)
    return LabeledMesh("box_0", "box", np.asarray(tm.vertices), np.asarray(tm.faces), labels, ("left", "right"))


class TestMeshToSurfels:
    def test_vertices_method(self):
        cloud = mesh_to_surfels(box_mesh(), SurfelCfg(method="vertices", half_diagonal_m=0.15))
        assert len(cloud) == 26
        lo, hi = cloud.points.min(0).values, cloud.points.max(0).values
        assert float(0.5 * (hi - lo).norm()) == pytest.approx(0.15, rel=1e-5)
        assert torch.allclose(cloud.radii, torch.full((26,), 0.01))
        torch.testing.assert_close(cloud.normals.norm(dim=1), torch.ones(26))
        side = cloud.points[:, 0].abs() > 1e-6          # vertices at x = 0 touch both labels
        assert ((cloud.points[side, 0] < 0) == (cloud.labels[side] == 0)).all()

    def test_sample_is_deterministic_and_labelled(self):
        cfg = SurfelCfg(method="sample", num_points=500, seed=3, half_diagonal_m=None)
        a, b = mesh_to_surfels(box_mesh(), cfg), mesh_to_surfels(box_mesh(), cfg)
        torch.testing.assert_close(a.points, b.points)
        c = mesh_to_surfels(box_mesh(), SurfelCfg(method="sample", num_points=500, seed=4, half_diagonal_m=None))
        assert not torch.equal(a.points, c.points)
        assert ((a.points[:, 0] > 0) == (a.labels == 1)).all()
        # area-weighted: faces of x>0 and x<0 have equal area, about half the points each
        assert 0.4 < float(a.labels.float().mean()) < 0.6

    @pytest.mark.parametrize("problem, mesh", [
        ("empty", LabeledMesh("e", "c", np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64), ("a",))),
        ("non-finite", LabeledMesh("n", "c", np.full((3, 3), np.nan), np.array([[0, 1, 2]]), np.zeros(1, np.int64),
                                   ("a",))),
    ])
    def test_exception(self, problem, mesh):
        with pytest.raises(ValueError, match=problem):
            mesh_to_surfels(mesh)


def test_vertex_majority_ties_to_smallest_label():
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    out = vertex_labels_by_majority(faces, np.array([1, 0]), 5, 2)
    np.testing.assert_array_equal(out, [0, 1, 0, 0, -1])


def test_normals_of_a_plane():
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(size=(200, 2)), np.zeros(200)]
    n = estimate_normals(pts)
    np.testing.assert_allclose(np.abs(n[:, 2]), 1.0, atol=1e-6)


def test_surfel_radii_rule():
    # a 2 cm grid in the plane z=0: the largest tangential 5-NN distance is 2, 2.83 or 4 cm
    g = np.stack(np.meshgrid(np.arange(10), np.arange(10)), -1).reshape(-1, 2) * 0.02
    pts = np.c_[g, np.zeros(len(g))]
    r = estimate_surfel_radii(pts, np.tile([0, 0, 1.0], (len(pts), 1)), point_radius=0.005)
    assert r.min() >= 0.01 - 1e-12 and r.max() <= 0.02 + 1e-12
    # neighbours along the normal do not count: a 1 mm column gives the floor
    col = np.c_[np.zeros(10), np.zeros(10), np.arange(10) * 0.02]
    r = estimate_surfel_radii(col, np.tile([0, 0, 1.0], (10, 1)), point_radius=0.005)
    np.testing.assert_allclose(r, 0.005)


def test_cache_roundtrip_and_atomicity(tmp_path):
    cache = SurfelCache(tmp_path)
    mesh, cfg = box_mesh(), SurfelCfg(method="sample", num_points=100, half_diagonal_m=None)
    a = cache.get_or_compute(mesh, cfg)
    files = list((tmp_path / "surfels").iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz"  # no temporary file left behind
    b = cache.get_or_compute(mesh, cfg)
    torch.testing.assert_close(a.points, b.points)
    files[0].write_bytes(b"garbage")                      # a corrupt entry is recomputed
    c = cache.get_or_compute(mesh, cfg)
    torch.testing.assert_close(a.points, c.points)
    other = cache.path(mesh, SurfelCfg(method="sample", num_points=101, half_diagonal_m=None).key())
    assert other != files[0]
