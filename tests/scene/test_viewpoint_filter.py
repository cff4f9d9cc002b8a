"""Viewpoint-aware filter: hand-made cases per condition, renderer-consistent views, fallback, loop twin."""

import math

import pytest
import torch

from bishtorch._reference.scene import viewpoint_filter_naive
from bishtorch.perception.clusters import segment_tabletop
from bishtorch.perception.fusion import FusionCfg, fuse_frames
from bishtorch.perception.viewpoint_filter import ViewFilterCfg, segments_occluded, view_geometry, viewpoint_filter
from bishtorch.pipeline.render import RenderCfg, render_views
from bishtorch.pipeline.views import ViewsCfg, view_rotations
from bishtorch.scene.depth import render_depth
from bishtorch.sensor.camera import look_at
from bishtorch.structures import CloudBatch, SurfelCloud
from tests.scene.boxes import CAM, box_scene, ring_poses

# Single-pose cases often reject every view: the fallback warning is expected there (tested on its own below).
pytestmark = pytest.mark.filterwarnings("ignore:viewpoint filter")

D = torch.float64
C = torch.tensor([0.9, 0.1, 0.08], dtype=D)
K = 8 * 3 + 0  # grid view theta_y = 135 deg, theta_z = 0: from above at 45 deg, axis (0.707, 0, -0.707)


def _sphere(n=400, r=0.05, center=C):
    """Fibonacci sphere plus the 6 axis points: bounding-box centre = ``center``, rho_max = ``r``."""
    k = torch.arange(n, dtype=D)
    z = 1 - (2 * k + 1) / n
    phi = k * math.pi * (3 - math.sqrt(5))
    s = (1 - z * z).sqrt()
    p = torch.stack([s * phi.cos(), s * phi.sin(), z], 1)
    axes = torch.cat([torch.eye(3, dtype=D), -torch.eye(3, dtype=D)])
    return torch.cat([p, axes]) * r + center


def _pose(eye, target, up=(0.0, 0.0, 1.0)):
    return look_at(torch.as_tensor(eye, dtype=D)[None], torch.as_tensor(target, dtype=D)[None],
                   up=torch.tensor(up, dtype=D))[0]


def _rot(v, axis, angle):
    """Rodrigues rotation of ``v [3]`` about unit ``axis``."""
    a = torch.nn.functional.normalize(axis, dim=0)
    return v * math.cos(angle) + torch.linalg.cross(a, v) * math.sin(angle) + a * (a @ v) * (1 - math.cos(angle))


@pytest.fixture(scope="module")
def cluster():
    return _sphere()


@pytest.fixture(scope="module")
def geo(cluster):
    return view_geometry(cluster)


def test_geometry_matches_renderer(cluster, geo):
    torch.testing.assert_close(geo.center, C)
    assert math.isclose(float(geo.rho_max), 0.05, rel_tol=1e-9)
    torch.testing.assert_close(geo.axes[K], torch.tensor([math.sqrt(0.5), 0.0, -math.sqrt(0.5)], dtype=D))
    torch.testing.assert_close(geo.origins, C - 0.05 * geo.axes)
    n = cluster.shape[0]
    batch = CloudBatch(cluster[None].float(), torch.zeros(1, n, 3), torch.full((1, n), 0.01),
                       torch.zeros(1, n, dtype=torch.long), torch.tensor([n]))
    res = render_views(batch, ViewsCfg(), RenderCfg(image_size=16))
    g32 = view_geometry(cluster.float(), ViewsCfg(), RenderCfg(image_size=16))
    torch.testing.assert_close(g32.poses, res.poses[0])
    torch.testing.assert_close(geo.axes, geo.poses[:, :3, 2])  # z axes point at the centre
    torch.testing.assert_close(torch.nn.functional.normalize(C - geo.poses[:, :3, 3], dim=1), geo.axes)


def test_pose_at_virtual_view_passes(cluster, geo):
    oa, z = geo.origins[K], geo.axes[K]
    pose = _pose(oa - 0.8 * z, oa)
    r = viewpoint_filter(cluster, pose, cluster, radii=0.01)
    assert r.compatible.shape == (40, 1) and bool(r.compatible[K, 0]) and bool(r.mask[K]) and not r.fallback
    assert float(r.alpha[K, 0]) < 1e-6 and float(r.beta[K, 0]) < 1e-6
    assert math.isclose(float(r.distance[K, 0]), 0.8, rel_tol=1e-9)
    assert bool(r.tested[K, 0]) and bool(r.unoccluded[K, 0])  # the cluster's own surfels at O_A do not count
    # Views from below the object (theta_y = 0: looking up) are not compatible with this pose.
    assert not bool(r.mask[:8].any())


def test_condition_1_field_of_view(cluster, geo):
    oa, z = geo.origins[K], geo.axes[K]
    eye = oa - 0.8 * z
    side = torch.tensor([0.0, 1.0, 0.0], dtype=D)
    for deg, ok in ((25.0, True), (35.0, False)):
        look = _rot(z, side, math.radians(deg))             # principal axis turned away from O_A
        r = viewpoint_filter(cluster, _pose(eye, eye + look), cluster, radii=0.01)
        assert math.isclose(float(r.alpha[K, 0]), math.radians(deg), abs_tol=1e-9)
        assert bool(r.fov[K, 0]) == ok and bool(r.direction[K, 0]) and bool(r.in_range[K, 0])
        assert bool(r.compatible[K, 0]) == ok


def test_condition_2_direction(cluster, geo):
    oa, z = geo.origins[K], geo.axes[K]
    side = torch.tensor([0.0, 1.0, 0.0], dtype=D)
    for deg, ok in ((40.0, True), (50.0, False)):
        ray = _rot(z, side, math.radians(deg))
        r = viewpoint_filter(cluster, _pose(oa - 0.8 * ray, oa), cluster, radii=0.01)
        assert math.isclose(float(r.beta[K, 0]), math.radians(deg), abs_tol=1e-9)
        assert bool(r.fov[K, 0]) and bool(r.direction[K, 0]) == ok and bool(r.compatible[K, 0]) == ok
    # A sensor on the opposite side looking at the object sees O_A inside its cone (condition 1 holds) but
    # from the opposite direction: condition 2 fails, and the ray crosses the object (condition 4).
    opp = _pose(C + 0.8 * z, C)
    r = viewpoint_filter(cluster, opp, cluster, ViewFilterCfg(all_pairs=True), radii=0.01)
    assert bool(r.fov[K, 0]) and not bool(r.direction[K, 0]) and not bool(r.unoccluded[K, 0])
    assert math.isclose(float(r.beta[K, 0]), math.pi, abs_tol=1e-6)


def test_condition_3_range(cluster, geo):
    oa, z = geo.origins[K], geo.axes[K]
    for dist, ok in ((0.45, False), (0.55, True), (1.95, True), (2.1, False)):
        r = viewpoint_filter(cluster, _pose(oa - dist * z, oa), cluster, radii=0.01)
        assert bool(r.in_range[K, 0]) == ok and bool(r.fov[K, 0]) and bool(r.direction[K, 0])
        assert bool(r.compatible[K, 0]) == ok and bool(r.tested[K, 0]) == ok


def test_condition_4_occlusion(cluster, geo):
    oa, z = geo.origins[K], geo.axes[K]
    pose = _pose(oa - 0.8 * z, oa)
    mid = oa - 0.4 * z
    g = torch.Generator().manual_seed(0)
    blob = mid + 0.004 * torch.randn(20, 3, generator=g, dtype=D)
    scene_pts = torch.cat([cluster, blob])
    r = viewpoint_filter(cluster, pose, scene_pts, radii=0.01)
    assert bool(r.fov[K, 0] & r.direction[K, 0] & r.in_range[K, 0]) and not bool(r.unoccluded[K, 0])
    assert not bool(r.compatible[K, 0])
    # The same blob 3 cm off the ray does not occlude (radius 1 cm) ...
    off = blob + 0.03 * torch.tensor([0.0, 1.0, 0.0], dtype=D)
    assert bool(viewpoint_filter(cluster, pose, torch.cat([cluster, off]), radii=0.01).compatible[K, 0])
    # ... unless the occluder radius covers it; min_hits above the blob's size ignores it again.
    big = viewpoint_filter(cluster, pose, torch.cat([cluster, off]), ViewFilterCfg(min_radius=0.04), radii=0.01)
    assert not bool(big.compatible[K, 0])
    many = viewpoint_filter(cluster, pose, scene_pts, ViewFilterCfg(min_hits=21), radii=0.01)
    assert bool(many.compatible[K, 0])
    # A surfel within end_margin of O_A is ignored; condition 4 off ignores everything.
    near = torch.cat([cluster, (oa - 0.01 * z)[None]])
    assert bool(viewpoint_filter(cluster, pose, near, radii=0.01).compatible[K, 0])
    assert bool(viewpoint_filter(cluster, pose, scene_pts, ViewFilterCfg(occlusion=False)).compatible[K, 0])
    # Direct kernel check.
    a, b = pose[None, :3, 3], oa[None]
    assert segments_occluded(a, b, blob, 0.01).tolist() == [True]
    assert segments_occluded(a, b, off, 0.01).tolist() == [False]


def test_no_view_survives(cluster, geo):
    far = _pose(geo.origins[K] - 5.0 * geo.axes[K], geo.origins[K])
    with pytest.warns(RuntimeWarning, match="falling back"):
        r = viewpoint_filter(cluster, far, None)
    assert r.fallback and bool(r.mask.all()) and not bool(r.accepted.any())
    r = viewpoint_filter(cluster, far, None, ViewFilterCfg(on_empty="none"))
    assert not r.fallback and not bool(r.mask.any())
    with pytest.raises(ValueError, match="no virtual view"):
        viewpoint_filter(cluster, far, None, ViewFilterCfg(on_empty="raise"))


def test_bad_input(cluster):
    with pytest.raises(ValueError, match="scan poses"):
        viewpoint_filter(cluster, torch.eye(3, dtype=D), None)
    with pytest.raises(ValueError, match="scan poses"):
        viewpoint_filter(cluster, torch.zeros(0, 4, 4, dtype=D), None)
    with pytest.raises(ValueError, match="cluster points"):
        viewpoint_filter(cluster[:0], torch.eye(4, dtype=D), None)
    with pytest.raises(ValueError, match="surfel points"):
        viewpoint_filter(cluster, torch.eye(4, dtype=D), torch.zeros(5, 2, dtype=D))
    with pytest.raises(ValueError, match="on_empty"):
        ViewFilterCfg(on_empty="maybe")


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("views", [ViewsCfg(), ViewsCfg(kind="fibonacci", num_views=24)])
def test_matches_loop_twin(seed, views):
    g = torch.Generator().manual_seed(seed)
    cluster = C + 0.06 * (torch.rand(150, 3, generator=g, dtype=D) - 0.5) * torch.tensor([1.0, 0.6, 1.4], dtype=D)
    geo = view_geometry(cluster, views)
    V = geo.axes.shape[0]
    # Scan poses near random virtual views (perturbed), plus fully random ones.
    ks = torch.randint(0, V, (8,), generator=g)
    dist = 0.3 + 2.0 * torch.rand(8, generator=g, dtype=D)
    jitter = 0.4 * torch.randn(8, 3, generator=g, dtype=D)
    eye = geo.origins[ks] - dist[:, None] * torch.nn.functional.normalize(geo.axes[ks] + jitter, dim=1)
    target = geo.origins[ks] + 0.15 * torch.randn(8, 3, generator=g, dtype=D)
    eye = torch.cat([eye, C + torch.randn(3, 3, generator=g, dtype=D)])
    target = torch.cat([target, C.expand(3, 3)])
    poses = look_at(eye, target, up=torch.tensor([0.3, 0.2, 0.93], dtype=D))
    # Map: the cluster, random clutter, and blobs on a few of the observation segments.
    blobs = [eye[i] + 0.6 * (geo.origins[ks[i]] - eye[i]) + 0.005 * torch.randn(3, 3, generator=g, dtype=D)
             for i in range(0, 8, 3)]
    pts = torch.cat([cluster, 0.5 * torch.randn(60, 3, generator=g, dtype=D) + C] + blobs)
    rad = 0.002 + 0.02 * torch.rand(pts.shape[0], generator=g, dtype=D)
    for cfg in (ViewFilterCfg(on_empty="none"), ViewFilterCfg(on_empty="none", all_pairs=True, end_margin=0.05)):
        got = viewpoint_filter(cluster, poses, pts, cfg, views, radii=rad)
        want = viewpoint_filter_naive(cluster, poses, pts, rad, cfg, view_rotations(views))
        for name in ("fov", "direction", "in_range", "unoccluded", "compatible", "accepted"):
            assert torch.equal(getattr(got, name), want[name]), name
    assert bool(got.accepted.any()) and not bool(got.accepted.all())
    assert bool((~got.unoccluded).any())


@pytest.fixture(scope="module")
def tabletop():
    scene = box_scene(((0.0, 0.0, 0.12, 0.08, 0.1), (0.2, 0.12, 0.06, 0.06, 0.15)))
    poses = ring_poses(8, radius=0.75, elevation_deg=45.0, target=(0.0, 0.0, 0.05))
    frames = render_depth(scene, CAM, poses)
    fused = fuse_frames(frames, CAM, FusionCfg(voxel_size=0.01, bounds=((-0.4, -0.4, -0.05), (0.4, 0.4, 0.3))))
    return poses, fused, segment_tabletop(fused, scene=scene)


def test_tabletop_scan(tabletop):
    poses, fused, seg = tabletop
    cl = next(c for c in seg.clusters if c.object_id == 1)
    full = viewpoint_filter(cl.cloud, poses, fused)
    assert not full.fallback and 4 <= int(full.mask.sum()) < 40
    # Camera below the table (theta_y 0, 45) or level with it (90) never pass: the table occludes or the
    # directions differ; views from above (135, 180) pass.
    assert not bool(full.mask[:16].any()) and bool(full.mask[24:].any())
    # Part of the path accepts a subset of the views.
    half = viewpoint_filter(cl.cloud, poses[:4], fused, ViewFilterCfg(on_empty="none"))
    assert bool((half.mask <= full.mask).all()) and int(half.mask.sum()) < int(full.mask.sum())
    # A surfel cloud and its bare points give the same answer (map radii used in both).
    same = viewpoint_filter(cl.cloud.points, poses, fused)
    assert torch.equal(same.mask, full.mask)
    assert isinstance(cl.cloud, SurfelCloud)


def test_device_follows_cluster(cluster, geo, device):
    oa, z = geo.origins[K], geo.axes[K]
    poses = torch.stack([_pose(oa - 0.8 * z, oa), _pose(C + 0.8 * z, C)])
    ref = viewpoint_filter(cluster, poses, cluster, radii=0.01)
    got = viewpoint_filter(cluster.float().to(device), poses.to(device), cluster.float().to(device), radii=0.01)
    assert got.mask.device.type == device.type and got.alpha.dtype == torch.float32
    assert torch.equal(got.compatible.cpu(), ref.compatible)
