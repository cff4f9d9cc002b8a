"""Ray-cast depth frames: plane depth, object ids and part labels, range cut, batch == loop."""

import numpy as np
import pytest
import torch

from bishtorch.scene.depth import render_depth
from bishtorch.scene.tabletop import Scene, SceneCfg, SceneObject, box_mesh
from bishtorch.sensor.camera import CameraCfg, backproject, look_at, transform_points
from bishtorch.structures import LabeledMesh

CAM = CameraCfg(width=40, height=30, fx=40.0, fy=40.0, cx=20.0, cy=15.0, min_range=0.3, max_range=2.0)


def _down(height, xy=(0.0, 0.0)):
    """Camera pose at ``height`` above ``xy`` looking straight down (image x = world -y... any roll)."""
    eye = torch.tensor([[xy[0], xy[1], height]], dtype=torch.float64)
    return look_at(eye, eye - torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64),
                   up=torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64))[0]


def _scene(with_box=True):
    """Table top at z = 0 (2 x 2 m) and a 0.2 m cube on it whose top faces carry label 1, the rest 0."""
    tv, tf = box_mesh((0.0, 0.0, -0.02), (2.0, 2.0, 0.04))
    objs = []
    if with_box:
        v, f = box_mesh((0.0, 0.0, 0.1), (0.2, 0.2, 0.2))
        n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        labels = (n[:, 2] > 0).astype(np.int64)
        mesh = LabeledMesh("box", "box", v, f, labels, ("side", "top"))
        objs = [SceneObject(1, mesh, np.eye(4), 0.15, np.zeros(2))]
    return Scene(SceneCfg(table_center=(0.0, 0.0, 0.0)), tv, tf, objs)


def test_plane_at_known_distance():
    f = render_depth(_scene(with_box=False), CAM, _down(1.0))
    assert f.depth.shape == (30, 40) and f.depth.dtype == torch.float32
    torch.testing.assert_close(f.depth, torch.ones(30, 40), atol=1e-5, rtol=0)
    assert bool((f.object_id == 0).all()) and bool((f.part_label == -1).all())
    torch.testing.assert_close(f.normal, torch.tensor([0.0, 0.0, -1.0]).expand(30, 40, 3), atol=1e-5, rtol=0)
    pts = transform_points(f.pose, backproject(f.depth.double(), CAM))
    torch.testing.assert_close(pts[..., 2], torch.zeros(30, 40, dtype=torch.float64), atol=1e-5, rtol=0)


def test_object_ids_and_labels():
    f = render_depth(_scene(), CAM, _down(1.0))
    # Centre pixels see the cube top at z = 0.2 (depth 0.8), label 1; corners see the table.
    assert f.object_id[15, 20] == 1 and f.part_label[15, 20] == 1
    assert f.depth[15, 20] == pytest.approx(0.8, abs=1e-5)
    assert f.object_id[0, 0] == 0 and f.part_label[0, 0] == -1
    # The cube's top spans 0.2 / 0.8 * 40 = 10 px: columns 15..24 of the centre row.
    row = f.object_id[15]
    assert row[15:25].eq(1).all() and row[:14].eq(0).all() and row[26:].eq(0).all()
    # From the side the cube's side faces (label 0) show up.
    side = look_at(torch.tensor([[1.0, 0.0, 0.3]], dtype=torch.float64),
                   torch.tensor([[0.0, 0.0, 0.1]], dtype=torch.float64))[0]
    fs = render_depth(_scene(), CAM, side)
    assert set(fs.part_label[fs.object_id == 1].unique().tolist()) == {0, 1}


def test_out_of_range_dropped():
    near = render_depth(_scene(), CameraCfg(**{**CAM.__dict__, "min_range": 0.9}), _down(1.0))
    assert bool((near.depth[15, 15:25] == 0).all()) and bool((near.object_id[15, 15:25] == -1).all())
    assert bool((near.part_label[15, 15:25] == -1).all()) and near.object_id[0, 0] == 0
    far = render_depth(_scene(), CAM, _down(3.0))
    assert bool((far.depth == 0).all()) and bool((far.object_id == -1).all())
    assert bool((far.normal == 0).all())


def test_batch_equals_loop():
    poses = torch.stack([_down(1.0), _down(1.2, (0.1, 0.05)), _down(0.9, (-0.1, 0.0))])
    scene = _scene()
    batch = render_depth(scene, CAM, poses, chunk=2)
    assert batch.depth.shape == (3, 30, 40)
    for i in range(3):
        one = render_depth(scene, CAM, poses[i])
        for name in ("depth", "object_id", "part_label", "normal", "pose"):
            torch.testing.assert_close(getattr(batch[i], name), getattr(one, name))
