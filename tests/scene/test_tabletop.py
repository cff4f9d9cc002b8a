"""Tabletop scenes: non-overlapping seeded placement on the table, id / label mapping."""

import numpy as np
import pytest

from bishtorch.data.procedural import make_object
from bishtorch.scene.tabletop import SceneCfg, make_scene


@pytest.fixture(scope="module")
def objects():
    return [make_object("jug", 1), make_object("cup", 2), make_object("hammer", 3)]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_placement_no_overlap_on_table(objects, seed):
    cfg = SceneCfg()
    scene = make_scene(objects, seed, cfg)
    assert [o.object_id for o in scene.objects] == [1, 2, 3]
    top = cfg.table_center[2]
    for o in scene.objects:
        v = o.mesh.vertices
        assert v[:, 2].min() == pytest.approx(top, abs=1e-9)  # resting on the top
        lo = np.array(cfg.table_center[:2]) - np.array(cfg.placement_size) / 2
        hi = np.array(cfg.table_center[:2]) + np.array(cfg.placement_size) / 2
        assert (v[:, :2] >= lo - 1e-9).all() and (v[:, :2] <= hi + 1e-9).all()
    for i, a in enumerate(scene.objects):
        assert np.linalg.norm(a.mesh.vertices[:, :2] - a.center, axis=1).max() <= a.radius + 1e-9
        for b in scene.objects[i + 1:]:  # bounding circles apart by the gap, hence meshes too
            assert np.linalg.norm(a.center - b.center) >= a.radius + b.radius + cfg.min_gap - 1e-9
            d = np.linalg.norm(a.mesh.vertices[::5, None, :2] - b.mesh.vertices[None, ::5, :2], axis=-1).min()
            assert d >= cfg.min_gap - 1e-9


def test_seeded_and_labels_kept(objects):
    a, b, c = make_scene(objects, 5), make_scene(objects, 5), make_scene(objects, 6)
    assert all(np.array_equal(x.mesh.vertices, y.mesh.vertices) for x, y in zip(a.objects, b.objects, strict=True))
    assert not np.allclose(a.objects[0].pose, c.objects[0].pose)
    for o, src in zip(a.objects, objects, strict=True):
        assert np.array_equal(o.mesh.face_labels, src.face_labels) and o.category == src.category
        np.testing.assert_allclose(np.c_[src.vertices, np.ones(len(src.vertices))] @ o.pose.T,
                                   np.c_[o.mesh.vertices, np.ones(len(src.vertices))], atol=1e-12)


def test_raycasting_maps(objects):
    scene = make_scene(objects[:2], 0)
    _, geom_obj, face_off, labels = scene.raycasting()
    assert geom_obj.tolist() == [0, 1, 2]
    assert (labels[:12] == -1).all()
    o1 = scene.objects[0].mesh
    assert np.array_equal(labels[face_off[1]:face_off[1] + len(o1.faces)], o1.face_labels)


def test_does_not_fit():
    with pytest.raises(ValueError, match="no free place"):
        make_scene([make_object("jug", i) for i in range(12)], 0)
