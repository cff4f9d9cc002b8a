"""End-to-end scene pipeline on a small camera: scan a two-object procedural scene along a short IK path, fuse,
extract the clusters, filter the views and run BiSH-PA; plus the errors on bad input."""

import pytest
import torch

from bishtorch.data.procedural import make_object
from bishtorch.data.surfels import SurfelCfg, mesh_to_surfels
from bishtorch.perception.clusters import ClusterCfg
from bishtorch.perception.fusion import FusionCfg
from bishtorch.perception.stages import cluster_cloud, extract_objects, fuse_scan
from bishtorch.perception.viewpoint_filter import ViewFilterCfg, viewpoint_filter
from bishtorch.pipeline.bank import BankCfg
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.pipeline.views import ViewsCfg
from bishtorch.scene.depth import render_depth
from bishtorch.scene.noise import NoiseCfg, apply_noise
from bishtorch.scene.scan import capture_times, simulate_scan
from bishtorch.scene.scan_path import ScanPath, ScanPathCfg, make_scan_path, partial_path
from bishtorch.scene.tabletop import make_scene
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import SceneError, SurfelMap
from bishtorch.task.flow import ScenePipelineCfg, run_scene, segment_clusters

# Astra-S field of view at 80 x 60 px (~1 cm per pixel at 0.7 m); a 6-pose path over the default arcs.
CAM = CameraCfg.from_fov(80, 60, CameraCfg().fov_x_deg, min_range=0.4, max_range=2.0)
FUSION = FusionCfg(voxel_size=0.01)
PATH_CFG = ScanPathCfg(poses_per_arc=3, ik_starts=2, ik_iters=60)
SEG_CFG = SegmenterCfg(ViewsCfg(), RenderCfg(image_size=32), BankCfg(k_proto=1))


@pytest.fixture(scope="module")
def path():
    return make_scan_path(PATH_CFG)


@pytest.fixture(scope="module")
def scene():
    return make_scene([make_object("cup", 0), make_object("hammer", 1)], seed=0)


@pytest.fixture(scope="module")
def scan(scene, path):
    return simulate_scan(scene, path, CAM, NoiseCfg(), seed=3)


@pytest.fixture(scope="module")
def fused(scan):
    return fuse_scan(scan, CAM, FUSION)


@pytest.fixture(scope="module")
def seg(fused, scene):
    return extract_objects(fused, ClusterCfg(), scene)


@pytest.fixture(scope="module")
def segmenter():
    cfg = SurfelCfg(method="sample", num_points=600, half_diagonal_m=None, radius_rule="knn")
    clouds = [mesh_to_surfels(make_object(c, s, f"{c}_{s}"), cfg) for c in ("cup", "hammer") for s in (5, 6)]
    return BishSegmenter.build(clouds, SEG_CFG)


def test_scan_frames_poses_times(scan, scene, path):
    F = len(path)
    assert len(scan) == F and scan.frames.depth.shape == (F, CAM.height, CAM.width)
    assert scan.frames.object_id.shape == scan.frames.part_label.shape == (F, CAM.height, CAM.width)
    assert scan.q.shape == (F, 6) and torch.equal(scan.q, path.q)
    torch.testing.assert_close(scan.poses, path.camera_poses.double())
    assert scan.times.dtype == torch.float64 and bool((scan.times.diff() > 0).all())
    # The frames are render_depth + apply_noise of the batch.
    want = apply_noise(render_depth(scene, CAM, path.camera_poses), CAM, NoiseCfg(), 3)
    assert torch.equal(scan.frames.depth, want.depth) and torch.equal(scan.frames.object_id, want.object_id)
    assert torch.equal(scan.frames.part_label, want.part_label)
    # Both objects and the table are seen; some pixels were dropped by the noise model.
    assert set(scan.frames.object_id.unique().tolist()) >= {-1, 0, 1, 2}
    clean = simulate_scan(scene, path, CAM, None)
    assert not clean.noisy and int((clean.frames.depth > 0).sum()) > int((scan.frames.depth > 0).sum())


def test_partial_scan_is_prefix(scan, scene, path):
    half = partial_path(path, 0.5)
    part = simulate_scan(scene, half, CAM, None)
    pre = simulate_scan(scene, path, CAM, None).prefix(len(half))
    assert torch.equal(part.frames.depth, pre.frames.depth) and torch.equal(part.times, pre.times)
    assert torch.equal(part.frames.part_label, pre.frames.part_label) and torch.equal(part.q, pre.q)
    noisy = scan.prefix(len(half))
    assert len(noisy) == 3 and torch.equal(noisy.frames.depth, scan.frames.depth[:3])


def test_capture_times():
    q = torch.tensor([[0.0] * 6, [0.5, 0, 0, 0, -1.0, 0], [0.5, 0, 0, 0, -1.0, 0]], dtype=torch.float64)
    t = capture_times(q, joint_speed=0.5, dwell_s=0.25)
    torch.testing.assert_close(t, torch.tensor([0.25, 0.25 + 2.0 + 0.25, 2.5 + 0.25], dtype=torch.float64))


def test_clusters_match_objects(seg, fused, scene):
    assert all(0.0 <= c.purity <= 1.0 for c in seg.clusters)
    for obj in scene.objects:
        mine = [c for c in seg.clusters if c.object_id == obj.object_id]
        assert mine, f"no cluster for {obj.mesh.name}"
        assert min(c.purity for c in mine) > 0.9
        # The object's clusters hold most of the map points fused with its id above the table.
        got = sum(int((fused.object_id[c.index] == obj.object_id).sum()) for c in mine)
        total = int(((fused.object_id == obj.object_id) & seg.above).sum())
        assert got >= 0.9 * total
        assert mine[0].cloud.category == obj.category
    cup = next(c for c in seg.clusters if c.object_id == 1)
    assert len(cup) >= 100
    cloud = cluster_cloud(cup, "x")
    assert cloud.category == "" and bool((cloud.labels == -1).all()) and torch.equal(cloud.points, cup.cloud.points)


def test_segment_clusters_matches_predict(seg, fused, scan, segmenter):
    res = segment_clusters(seg, fused, scan.poses, segmenter, ViewFilterCfg())
    assert len(res) == len(seg.clusters)
    V = 40
    for r, cl in zip(res, seg.clusters, strict=True):
        assert r.labels.shape == (len(cl),) and r.views.shape == (V,) and r.views.dtype == torch.bool
        assert r.filter is not None and r.filter.mask.shape == (V,) and r.filter.compatible.shape == (V, len(scan))
        assert torch.equal(r.views, r.filter.mask) and not r.fallback
        assert 0 < int(r.views.sum()) < V
        L = len(segmenter.bank.label_names[r.category])
        assert bool(((r.labels >= -1) & (r.labels < L)).all())
        assert set(r.seconds) == {"filter", "render", "categorize", "segment"}
        assert r.object_id == cl.object_id
        # Reference: the segmenter's own predict on the same cloud and view mask.
        (want,) = segmenter.predict(r.cloud, views=r.filter.mask)
        assert want.category == r.category and torch.equal(want.labels, r.labels)
        torch.testing.assert_close(want.scores, r.scores)
    # Without the filter every view with a silhouette is used, and the result is plain predict.
    (r0,) = segment_clusters(_first(seg), fused, scan.poses, segmenter, None)
    (want,) = segmenter.predict(r0.cloud)
    assert r0.filter is None and bool(r0.views.all()) and torch.equal(want.labels, r0.labels)


def _first(seg):
    return type(seg)(seg.plane, seg.plane_inliers, seg.above, seg.cluster_of, seg.clusters[:1])


def test_filter_fallback(seg, fused, scan, segmenter):
    far = scan.poses.clone()
    far[:, 2, 3] += 10.0                                     # every scan pose out of the sensor range
    with pytest.warns(RuntimeWarning, match="falling back"):
        (r,) = segment_clusters(_first(seg), fused, far, segmenter, ViewFilterCfg())
    assert r.fallback and bool(r.views.all()) and not bool(r.filter.accepted.any())
    with pytest.raises(SceneError, match="kept no virtual view"):
        segment_clusters(_first(seg), fused, far, segmenter, ViewFilterCfg(on_empty="none"))


def test_run_scene(scene, path, segmenter):
    cfg = ScenePipelineCfg(camera=CAM, noise=None, fusion=FUSION)
    out = run_scene(scene, partial_path(path, 0.5), segmenter, cfg)
    assert set(out.seconds) == {"scan", "fuse", "clusters", "bish"} and len(out.scan) == 3
    assert len(out.clusters) == len(out.segmentation.clusters) >= 1
    assert all(len(r.labels) == len(c) for r, c in zip(out.clusters, out.segmentation.clusters, strict=True))
    # each scene object is one cluster, matched to it; the hammer is called a hammer at half the path (the cup,
    # seen from few poses on this 80 x 60 camera, is not), and every label is one of the predicted category's
    objects = {r.object_id: r for r in out.clusters}
    assert sorted(objects) == sorted(o.object_id for o in scene.objects)
    assert all(r.purity >= 0.9 for r in out.clusters)
    assert objects[scene.objects[1].object_id].category == "hammer"
    for r in out.clusters:
        n_labels = len(segmenter.bank.label_names[r.category])
        assert r.category in ("cup", "hammer") and 0 <= int(r.labels.min()) and int(r.labels.max()) < n_labels


def _plane_map(n=30, z=0.0):
    g = torch.linspace(-0.2, 0.2, n)
    x, y = torch.meshgrid(g, g, indexing="ij")
    p = torch.stack([x.flatten(), y.flatten(), torch.full((n * n,), z)], 1)
    N = p.shape[0]
    nrm = torch.tensor([0.0, 0.0, 1.0]).expand(N, 3).clone()
    return SurfelMap(p, nrm, torch.full((N,), 0.005), torch.zeros(N, dtype=torch.long),
                     torch.full((N,), -1, dtype=torch.long))


def test_bad_input(scan, seg, fused, segmenter):
    empty = scan.prefix(1)
    empty.frames = empty.frames.with_(depth=torch.zeros_like(empty.frames.depth))
    with pytest.raises(SceneError, match="empty frames"):
        fuse_scan(empty, CAM, FUSION)
    none = scan.prefix(1)
    none.frames = none.frames.with_(depth=none.frames.depth[:0])
    with pytest.raises(SceneError, match="no frames"):
        fuse_scan(none, CAM, FUSION)
    nopose = scan.prefix(2)
    nopose.frames = nopose.frames.with_(pose=None)
    with pytest.raises(SceneError, match="without camera poses"):
        fuse_scan(nopose, CAM, FUSION)
    bad = scan.prefix(2)
    bad.frames = bad.frames.with_(pose=bad.frames.pose[:1])
    with pytest.raises(SceneError, match="pose"):
        fuse_scan(bad, CAM, FUSION)
    with pytest.raises(SceneError, match="px, camera"):
        fuse_scan(scan.prefix(1), CameraCfg.from_fov(40, 30, 60.0), FUSION)
    with pytest.raises(SceneError, match="no cluster found"):
        extract_objects(_plane_map())
    with pytest.raises(SceneError, match="empty surfel map"):
        extract_objects(_plane_map().select(torch.zeros(900, dtype=torch.bool)))
    with pytest.raises(SceneError, match="scan path has no usable poses"):
        simulate_scan(None, ScanPath(torch.zeros(0, 6), torch.zeros(0, 4, 4), torch.zeros(0, 4, 4)), CAM)
    with pytest.raises(SceneError, match="prefix"):
        scan.prefix(0)
    cl = seg.clusters[0]
    hollow = type(cl)(cl.cloud.to(), cl.index[:0], cl.object_id, cl.purity)
    hollow.cloud.points = hollow.cloud.points[:0]
    with pytest.raises(SceneError, match="is empty"):
        cluster_cloud(hollow)
    tiny = type(cl)(cl.cloud.to(), cl.index[:5], cl.object_id, cl.purity)
    for a in ("points", "normals", "radii", "labels"):
        setattr(tiny.cloud, a, getattr(tiny.cloud, a)[:5])
    with pytest.raises(SceneError, match="at least 10"):
        segment_clusters(type(seg)(seg.plane, seg.plane_inliers, seg.above, seg.cluster_of, [tiny]), fused,
                         scan.poses, segmenter)
    with pytest.raises(SceneError, match="no cluster to segment"):
        segment_clusters(type(seg)(seg.plane, seg.plane_inliers, seg.above, seg.cluster_of, []), fused,
                         scan.poses, segmenter)


@pytest.mark.parametrize("cell", [0.015, 0.3])
def test_binned_occlusion_equals_all_pairs(seg, fused, scan, cell):
    """The filter's binned occluder test (fast path) against the all-pairs one, on the fused tabletop map, for
    every (view, pose) pair; and on random clutter with large radii against the loop twin."""
    from bishtorch._reference.scene import viewpoint_filter_naive
    from bishtorch.perception.viewpoint_filter import segments_occluded
    from bishtorch.pipeline.views import view_rotations

    for cl in seg.clusters:
        fast = viewpoint_filter(cl.cloud, scan.poses, fused, ViewFilterCfg(all_pairs=True, cell_size=cell))
        ref = viewpoint_filter(cl.cloud, scan.poses, fused, ViewFilterCfg(all_pairs=True, cell_size=None))
        assert torch.equal(fast.unoccluded, ref.unoccluded) and torch.equal(fast.mask, ref.mask)
        assert bool((~fast.unoccluded).any()) and bool(fast.unoccluded.any())
    g = torch.Generator().manual_seed(1)
    pts = torch.rand(3000, 3, generator=g, dtype=torch.float64) * torch.tensor([1.0, 1.0, 0.4], dtype=torch.float64)
    rad = 0.001 + 0.05 * torch.rand(3000, generator=g, dtype=torch.float64)
    a, b = torch.rand(200, 3, generator=g, dtype=torch.float64), torch.rand(200, 3, generator=g, dtype=torch.float64)
    for hits in (1, 3):
        cfg = ViewFilterCfg(min_hits=hits, cell_size=cell)
        got = segments_occluded(a, b, pts, rad, cfg)
        want = segments_occluded(a, b, pts, rad, ViewFilterCfg(min_hits=hits, cell_size=None))
        assert torch.equal(got, want) and 0 < int(got.sum()) < 200
    cluster = fused.points[seg.clusters[0].index][:60].double()
    poses = scan.poses[:3]
    occ = fused.points[::40].double()
    cfg = ViewFilterCfg(on_empty="none", all_pairs=True, cell_size=cell)
    got = viewpoint_filter(cluster, poses, occ, cfg, radii=0.01)
    want = viewpoint_filter_naive(cluster, poses, occ, torch.tensor(0.01, dtype=torch.float64), cfg,
                                  view_rotations(ViewsCfg()))
    assert torch.equal(got.unoccluded, want["unoccluded"]) and torch.equal(got.compatible, want["compatible"])
