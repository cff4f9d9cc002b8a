"""Table plane by RANSAC, Euclidean clusters matched one-to-one to the objects, clustering == BFS twin."""

import math

import pytest
import torch

from bishtorch._reference.scene import euclidean_clusters_naive
from bishtorch.perception.clusters import ClusterCfg, euclidean_clusters, fit_table_plane, segment_tabletop
from bishtorch.perception.fusion import FusionCfg, fuse_frames
from bishtorch.scene.depth import render_depth
from bishtorch.sensor.frames import SurfelMap
from bishtorch.structures import SurfelCloud
from tests.scene.boxes import CAM, box_scene, ring_poses

BOXES = ((0.0, 0.0, 0.12, 0.08, 0.1), (0.2, 0.12, 0.06, 0.06, 0.15), (-0.17, 0.15, 0.05, 0.1, 0.05))


@pytest.fixture(scope="module")
def scene():
    return box_scene(BOXES)


@pytest.fixture(scope="module")
def fused(scene):
    frames = render_depth(scene, CAM, ring_poses(6))
    return fuse_frames(frames, CAM, FusionCfg(voxel_size=0.01, bounds=((-0.4, -0.4, -0.05), (0.4, 0.4, 0.3))))


def test_table_plane_and_clusters(scene, fused):
    seg = segment_tabletop(fused, ClusterCfg(), scene=scene)
    a, b, c, d = seg.plane.tolist()
    assert math.isclose(c, 1.0, abs_tol=1e-3) and abs(d) < 0.003  # z = 0, normal up
    table = fused.object_id == 0
    top = table & (fused.points[:, 2].abs() < 0.005)
    assert float(seg.plane_inliers[top].float().mean()) > 0.99
    assert not bool(seg.above[table & (fused.points[:, 2] < 0.005)].any())
    # One cluster per box, pure, most of each box's points.
    assert sorted(cl.object_id for cl in seg.clusters) == [1, 2, 3]
    for cl in seg.clusters:
        assert cl.purity > 0.98
        own = int((fused.object_id[fused.points[:, 2] > 0.02] == cl.object_id).sum())
        assert len(cl) >= 0.95 * own
        assert isinstance(cl.cloud, SurfelCloud) and cl.cloud.category == "box"
        assert cl.cloud.label_names == ("side", "top") and set(cl.cloud.labels.tolist()) <= {-1, 0, 1}
        assert bool((seg.cluster_of[cl.index] == seg.clusters.index(cl)).all())
    sizes = [len(cl) for cl in seg.clusters]
    assert sizes == sorted(sizes, reverse=True)
    # Without the scene: no category, same partition.
    bare = segment_tabletop(fused)
    assert [len(cl) for cl in bare.clusters] == sizes and bare.clusters[0].cloud.category == ""


def test_min_cluster_size(fused):
    smallest = min(len(cl) for cl in segment_tabletop(fused).clusters)
    seg = segment_tabletop(fused, ClusterCfg(min_cluster_size=smallest + 1))
    assert len(seg.clusters) == 2


def test_clusters_match_twin():
    g = torch.Generator().manual_seed(1)
    centres = torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.12, 0.05], [0.3, 0.3, 0.3]])
    pts = torch.cat([c + 0.015 * torch.randn(40, 3, generator=g) for c in centres] + [torch.rand(30, 3, generator=g)])
    for th, lo, hi in ((0.02, 1, None), (0.03, 5, None), (0.01, 2, 20)):
        got = euclidean_clusters(pts, th, lo, hi)
        want = euclidean_clusters_naive(pts, th, lo, hi)
        assert torch.equal(got, want)
    assert euclidean_clusters(pts[:0], 0.02).shape == (0,)


def test_tilted_plane_rejected():
    """A large wall is found first by RANSAC; it is rejected and the smaller horizontal plane is returned."""
    g = torch.Generator().manual_seed(2)
    wall = torch.stack([torch.zeros(3000), torch.rand(3000, generator=g), torch.rand(3000, generator=g)], 1)
    floor = torch.stack([torch.rand(800, generator=g) + 0.1, torch.rand(800, generator=g),
                         torch.full((800,), 0.3)], 1)
    pts = torch.cat([wall, floor])
    plane, inl = fit_table_plane(pts, ClusterCfg())
    assert plane[2] > 0.999 and math.isclose(float(plane[3]), -0.3, abs_tol=1e-3)
    assert bool(inl[3000:].all()) and int(inl[:3000].sum()) < 100
    with pytest.raises(ValueError, match="no plane"):
        fit_table_plane(wall, ClusterCfg(plane_tries=1))


def test_bad_input():
    empty = SurfelMap(torch.zeros(0, 3), torch.zeros(0, 3), torch.zeros(0), torch.zeros(0, dtype=torch.long),
                      torch.zeros(0, dtype=torch.long))
    with pytest.raises(ValueError, match="empty"):
        segment_tabletop(empty)
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        fit_table_plane(torch.zeros(2, 3))
