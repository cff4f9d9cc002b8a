"""TSDF fusion: points on the true surfaces, labels transferred, pixel convention unbiased, vote == loop twin."""

import numpy as np
import pytest
import torch

from bishtorch._reference.scene import vote_labels_naive
from bishtorch.perception.fusion import FusionCfg, fuse_frames, vote_labels
from bishtorch.scene.depth import render_depth
from bishtorch.scene.noise import apply_noise
from bishtorch.sensor.camera import look_at
from bishtorch.sensor.frames import SurfelMap
from tests.scene.boxes import CAM, box_scene, closest_truth, ring_poses

BOUNDS = ((-0.4, -0.4, -0.05), (0.4, 0.4, 0.3))


@pytest.fixture(scope="module")
def scene():
    return box_scene(((0.0, 0.0, 0.12, 0.08, 0.1), (0.2, 0.1, 0.06, 0.06, 0.15)))


@pytest.fixture(scope="module")
def frames(scene):
    return render_depth(scene, CAM, ring_poses(4))


@pytest.fixture(scope="module")
def fused(frames):
    return fuse_frames(frames, CAM, FusionCfg(voxel_size=0.01, bounds=BOUNDS))


def test_points_on_surfaces(scene, fused):
    assert isinstance(fused, SurfelMap) and len(fused) > 5000
    assert fused.points.dtype == torch.float32 and fused.normals.shape == fused.points.shape
    d, obj, _ = closest_truth(scene, fused.points)
    assert float(d.median()) < 0.002 and float(d.quantile(0.99)) < 0.008 and float(d.max()) < 0.02
    lo, hi = torch.tensor(BOUNDS[0]), torch.tensor(BOUNDS[1])
    assert bool(((fused.points >= lo) & (fused.points <= hi)).all())
    torch.testing.assert_close(fused.normals.norm(dim=1), torch.ones(len(fused)), atol=1e-4, rtol=0)
    # TSDF-gradient normals face free space: the table top's point up.
    top = (obj == 0) & (fused.points[:, 2].abs() < 0.005)
    assert float((fused.normals[top, 2] > 0.9).float().mean()) > 0.95
    assert float(fused.radii.min()) >= 0.005 - 1e-6 and float(fused.radii.max()) <= 0.04 + 1e-6


def test_labels_transferred(scene, fused):
    _, obj, lab = closest_truth(scene, fused.points)
    assert float((fused.object_id == obj).float().mean()) > 0.98
    on_obj = obj > 0
    assert float((fused.part_label[on_obj] == lab[on_obj]).float().mean()) > 0.97
    assert set(fused.object_id.unique().tolist()) <= {-1, 0, 1, 2}
    assert bool((fused.part_label[fused.object_id == 0] == -1).all())  # table: no part label
    cloud = fused.select(fused.object_id == 2).to_cloud("box2", "box", ("side", "top"))
    assert len(cloud) > 300 and set(cloud.labels.tolist()) == {0, 1}


def test_noisy_frames(scene, frames):
    m = fuse_frames(apply_noise(frames, CAM, seed=0), CAM, FusionCfg(voxel_size=0.01, bounds=BOUNDS))
    d, obj, _ = closest_truth(scene, m.points)
    assert float(d.median()) < 0.002 and float(d.quantile(0.95)) < 0.01
    assert float((m.object_id == obj).float().mean()) > 0.97


def test_tilted_plane_unbiased():
    """One oblique frame of the bare table: a half-pixel convention error would bias the height by ~5 mm."""
    eye = torch.tensor([[0.55, 0.0, 0.55]], dtype=torch.float64)
    pose = look_at(eye, torch.zeros(1, 3, dtype=torch.float64))[0]
    f = render_depth(box_scene(()), CAM, pose)
    m = fuse_frames(f, CAM, FusionCfg(voxel_size=0.005))
    assert abs(float(m.points[:, 2].median())) < 0.0015
    assert float(m.points[:, 2].abs().quantile(0.9)) < 0.004


def test_list_equals_batch_and_weight(frames):
    cfg = FusionCfg(voxel_size=0.01, bounds=BOUNDS)
    a = fuse_frames([frames[i] for i in range(len(frames))], CAM, cfg)
    b = fuse_frames(frames, CAM, cfg)
    torch.testing.assert_close(a.points, b.points)
    torch.testing.assert_close(a.object_id, b.object_id)
    # Requiring two observations keeps a subset of the surface.
    c = fuse_frames(frames, CAM, FusionCfg(voxel_size=0.01, bounds=BOUNDS, min_weight=2))
    assert 0 < len(c) < len(b)


def test_label_distance_cut(frames):
    m = fuse_frames(frames[:1], CAM, FusionCfg(voxel_size=0.01, bounds=BOUNDS, label_max_dist=1e-9))
    assert bool((m.object_id == -1).all()) and bool((m.part_label == -1).all())


def test_vote_labels_matches_twin():
    g = torch.Generator().manual_seed(3)
    for k in (1, 3, 5):
        obj = torch.randint(-1, 3, (300, k), generator=g)
        lab = torch.randint(-1, 2, (300, k), generator=g)
        missing = torch.rand(300, k, generator=g) < 0.3
        got = vote_labels(obj, lab, missing)
        want = vote_labels_naive(obj, lab, missing)
        assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])
    # Majority beats the nearest; ties go to the nearest.
    o, lb = vote_labels(torch.tensor([[1, 2, 2], [1, 2, 3]]), torch.zeros(2, 3, dtype=torch.long),
                        torch.zeros(2, 3, dtype=torch.bool))
    assert o.tolist() == [2, 1]


def test_bad_input(frames):
    with pytest.raises(ValueError, match="no frames"):
        fuse_frames([], CAM)
    with pytest.raises(ValueError, match="no valid depth"):
        fuse_frames(frames[0].with_(depth=torch.zeros_like(frames[0].depth)), CAM)
    with pytest.raises(ValueError, match="poses"):
        fuse_frames(frames[0].with_(pose=torch.eye(3, dtype=torch.float64)), CAM)
    with pytest.raises(ValueError, match="camera"):
        fuse_frames(frames[0].with_(depth=frames[0].depth[:-1]), CAM)
    with pytest.raises(ValueError, match="no surface"):
        fuse_frames(frames[0], CAM, FusionCfg(voxel_size=0.01, bounds=((5.0, 5.0, 5.0), (6.0, 6.0, 6.0))))
    np.testing.assert_raises(ValueError, FusionCfg, voxel_size=0.0)
