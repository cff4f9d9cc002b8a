"""Surfel rasterizer: exact agreement with the loop reference, pixel convention, edge cases.

Every equality test runs for both backends (``torch``: the bucketed implementation used on CUDA,
``numba``: the CPU kernel that ``backend="auto"`` picks for CPU tensors).
"""

import itertools

import pytest
import torch

from bishtorch._reference.rasterize import rasterize_surfels_naive
from bishtorch.ops.rasterize import label_images, rasterize_surfels, silhouettes
from bishtorch.pipeline.views import ViewsCfg, camera_poses, invert_rigid, view_rotations
from tests.conftest import one_torch_thread

_one_thread = pytest.fixture(autouse=True, scope="module")(one_torch_thread)  # small problems


def random_surfels(B=2, N=150, lengths=None, scale=0.07, seed=0, dtype=torch.float32):
    """Random surfels in a ball (cm-size disks, random orientations, some grazing)."""
    g = torch.Generator().manual_seed(seed)
    pts = torch.randn(B, N, 3, generator=g, dtype=torch.float64) * scale
    nrm = torch.nn.functional.normalize(torch.randn(B, N, 3, generator=g, dtype=torch.float64), dim=-1)
    nrm[:, : N // 6, 2] = 0.0  # grazing for the pole views
    nrm = torch.nn.functional.normalize(nrm, dim=-1)
    rad = torch.rand(B, N, generator=g, dtype=torch.float64) * 0.02 + 0.002
    if lengths is None:
        lengths = [N - 37 * b for b in range(B)]
    lengths = torch.tensor(lengths)
    for b in range(B):  # padding is garbage on purpose: it must never render
        pts[b, lengths[b]:] = 0.0
        rad[b, lengths[b]:] = 0.05
    return pts.to(dtype), nrm.to(dtype), rad.to(dtype), lengths


BACKENDS = ["torch", "numba"]


def some_views(B, rho, views=(0, 3, 13, 20, 27, 38), dtype=torch.float32):
    R = view_rotations(ViewsCfg())[list(views)]
    return invert_rigid(camera_poses(R, torch.as_tensor(rho, dtype=torch.float64).expand(B))).to(dtype)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("oriented,cull", list(itertools.product([True, False], [False, True])))
def test_matches_naive(oriented, cull, backend):
    pts, nrm, rad, lengths = random_surfels()
    w2c = some_views(2, 0.22)  # close: a few surfels are clipped by the 0.1 near plane
    kw = dict(image_size=40, focal=44.0, oriented=oriented, cull_backfaces=cull)
    ref = rasterize_surfels_naive(pts, nrm, rad, lengths, w2c, **kw)
    kw["backend"] = backend
    out = rasterize_surfels(pts, nrm, rad, lengths, w2c, **kw)
    assert out.dtype == torch.int64 and out.shape == (2, 6, 40, 40)
    assert 0.1 < (ref >= 0).float().mean() < 0.9  # a non-trivial image
    assert torch.equal(out, ref)
    n_threads = torch.get_num_threads()
    assert torch.equal(rasterize_surfels(pts, nrm, rad, lengths, w2c, num_workers=3, **kw), ref)
    assert torch.get_num_threads() == n_threads  # restored


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("oriented", [True, False])
def test_matches_naive_float64_small_chunks_no_culling(oriented, backend):
    pts, nrm, rad, lengths = random_surfels(N=100, seed=1, dtype=torch.float64)
    w2c = some_views(2, 0.3, views=(5, 17, 33), dtype=torch.float64)
    kw = dict(image_size=32, focal=40.0, oriented=oriented, max_radius_px=5.0)
    ref = rasterize_surfels_naive(pts, nrm, rad, lengths, w2c, **kw)
    for passes, mf in [(1, 1 << 16), (3, 500)]:
        out = rasterize_surfels(pts, nrm, rad, lengths, w2c, depth_passes=passes, max_fragments=mf,
                                backend=backend, **kw)
        assert torch.equal(out, ref)


@pytest.mark.parametrize("backend", BACKENDS)
def test_per_cloud_near_far_eps(backend):
    pts, nrm, rad, lengths = random_surfels(N=80, seed=2)
    w2c = some_views(2, 0.25, views=(9, 30))
    kw = dict(image_size=32, focal=36.0, near=torch.tensor([0.1, 0.2]), far=torch.tensor([5.0, 0.3]),
              normal_eps=torch.tensor([0.01, 0.05]))
    assert torch.equal(rasterize_surfels(pts, nrm, rad, lengths, w2c, backend=backend, **kw),
                       rasterize_surfels_naive(pts, nrm, rad, lengths, w2c, **kw))


@pytest.mark.parametrize("backend", BACKENDS)
def test_batch_equals_loop(device, backend):
    pts, nrm, rad, lengths = random_surfels(B=3, N=120, lengths=[120, 50, 0], seed=3)
    w2c = some_views(3, 0.3)
    args = [t.to(device) for t in (pts, nrm, rad, lengths, w2c)]
    out = rasterize_surfels(*args, image_size=48, focal=48.0, backend=backend)
    assert out.device.type == device.type
    for b in range(3):
        n = int(lengths[b])
        one = rasterize_surfels(args[0][b:b + 1, :n], args[1][b:b + 1, :n], args[2][b:b + 1, :n],
                                args[3][b:b + 1], args[4][b:b + 1], image_size=48, focal=48.0, backend=backend)
        assert torch.equal(out[b:b + 1], one)
    assert (out[2] == -1).all()  # the empty cloud


def _one_surfel(u0_px, r, W=16, f=16.0, z=1.0, oriented=True, backend="auto"):
    """A face-on surfel at depth z whose centre projects to column/row u0_px (pixel units)."""
    x = (u0_px - W / 2) * z / f
    pts = torch.tensor([[[x, x, z]]], dtype=torch.float64)
    nrm = torch.tensor([[[0.0, 0.0, -1.0]]], dtype=torch.float64)
    w2c = torch.eye(4, dtype=torch.float64).expand(1, 1, 4, 4)
    idx = rasterize_surfels(pts, nrm, torch.tensor([[r]], dtype=torch.float64), torch.tensor([1]), w2c,
                            W, f, oriented=oriented, backend=backend)
    return idx[0, 0] >= 0


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("oriented", [True, False])
def test_pixel_convention(oriented, backend):
    # pixel (row, col) has its centre at (col + 0.5, row + 0.5); the principal point W/2 = 8 is the
    # corner shared by pixels 7 and 8. A disk of radius 0.8 px centred there covers exactly 2 x 2 pixels
    # (their centres are 0.71 px away, the next ones 1.58 px).
    sil = _one_surfel(8.0, 0.8 / 16.0, oriented=oriented, backend=backend)
    expect = torch.zeros(16, 16, dtype=torch.bool)
    expect[7:9, 7:9] = True
    assert torch.equal(sil, expect)
    # centred on the centre of pixel (3, 3), radius 0.4 px: that pixel only
    sil = _one_surfel(3.5, 0.4 / 16.0, oriented=oriented, backend=backend)
    expect = torch.zeros(16, 16, dtype=torch.bool)
    expect[3, 3] = True
    assert torch.equal(sil, expect)
    # radius 1.2 px around a pixel centre: the pixel and its 4 neighbours (diagonals are 1.41 away)
    sil = _one_surfel(10.5, 1.2 / 16.0, oriented=oriented, backend=backend)
    assert int(sil.sum()) == 5 and sil[10, 9:12].all() and sil[9:12, 10].all()


@pytest.mark.parametrize("backend", BACKENDS)
def test_empty_and_behind_camera(backend):
    def render(pts, nrm, rad, lengths, w2c, **kw):
        return rasterize_surfels(pts, nrm, rad, lengths, w2c, 32, 32.0, backend=backend, **kw)

    pts, nrm, rad, lengths = random_surfels(N=50, lengths=[0, 0])
    w2c = some_views(2, 0.3)
    assert (render(pts, nrm, rad, lengths, w2c) == -1).all()
    # a cloud entirely behind the camera (z < 0), which would project into the image if mirrored
    pts, nrm, rad, lengths = random_surfels(B=1, N=60, lengths=[60])
    pts = pts * 0.5 + torch.tensor([0.0, 0.0, -0.3])
    w2c = torch.eye(4).expand(1, 2, 4, 4)
    assert (render(pts, nrm, rad, lengths, w2c) == -1).all()
    assert (render(pts, nrm, rad, lengths, w2c, oriented=False) == -1).all()
    # the same cloud in front renders
    assert (render(-pts, nrm, rad, lengths, w2c) >= 0).any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_near_far_grazing_and_culling(backend):
    pts = torch.tensor([[[0.0, 0.0, 0.05], [0.0, 0.0, 1.0], [0.0, 0.0, 6.0]]])
    w2c = torch.eye(4).expand(1, 1, 4, 4)
    rad = torch.full((1, 3), 0.05)
    lengths = torch.tensor([3])

    def render(nrm, **kw):
        return rasterize_surfels(pts, nrm, rad, lengths, w2c, 32, 32.0, backend=backend, **kw)

    facing = torch.tensor([[[0.0, 0.0, -1.0]] * 3])  # towards the camera
    idx = render(facing)
    assert set(idx.unique().tolist()) == {-1, 1}  # too near (0) and too far (2) are dropped
    away = -facing
    assert (render(away) == 1).any()  # no culling by default
    assert (render(away, cull_backfaces=True) == -1).all()
    assert (render(facing, cull_backfaces=True) == 1).any()
    edge_on = torch.tensor([[[1.0, 0.0, 0.0]] * 3])  # n . p_cam = 0
    assert (render(edge_on) == -1).all()


def test_label_images_and_silhouettes(device):
    index = torch.tensor([[[[-1, 0], [2, 1]]], [[[1, -1], [-1, -1]]]], device=device)  # [2, 1, 2, 2]
    labels = torch.tensor([[5, 6, 7], [8, 9, -1]], device=device)
    out = label_images(index, labels)
    assert out.tolist() == [[[[-1, 5], [7, 6]]], [[[9, -1], [-1, -1]]]]
    assert torch.equal(silhouettes(index), index >= 0)


# ---- the numba CPU kernel against the torch path and the loop twin on random clouds ----


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("oriented,cull", list(itertools.product([True, False], [False, True])))
def test_random_clouds_numba_torch_twin(dtype, oriented, cull):
    """A few hundred surfels per cloud, padded clouds of different lengths, per-cloud near / far / eps,
    views from all around (some surfels clipped by the near plane, some grazing)."""
    pts, nrm, rad, lengths = random_surfels(B=3, N=300, lengths=[300, 211, 57], seed=11, dtype=dtype)
    w2c = some_views(3, torch.tensor([0.24, 0.3, 0.4]), views=(1, 8, 19, 33), dtype=dtype)
    kw = dict(image_size=36, focal=40.0, oriented=oriented, cull_backfaces=cull,
              near=torch.tensor([0.1, 0.12, 0.1]), far=torch.tensor([5.0, 0.34, 5.0]),
              normal_eps=torch.tensor([0.01, 0.002, 0.03]))
    ref = rasterize_surfels_naive(pts, nrm, rad, lengths, w2c, **kw)
    assert 0.05 < (ref >= 0).float().mean() < 0.9
    out_numba = rasterize_surfels(pts, nrm, rad, lengths, w2c, backend="numba", **kw)
    out_torch = rasterize_surfels(pts, nrm, rad, lengths, w2c, backend="torch", **kw)
    assert torch.equal(out_numba, ref)
    assert torch.equal(out_torch, ref)
    assert torch.equal(rasterize_surfels(pts, nrm, rad, lengths, w2c, **kw), ref)  # "auto" on CPU


@pytest.mark.parametrize("oriented", [True, False])
def test_numba_wide_sprites_and_ties(oriented):
    """Sprites wider than the kernel's 16-pixel blocks, the max_radius_px clamp, sprites clipped at the
    image border, and exact depth ties (each surfel twice: the smaller index must win)."""
    g = torch.Generator().manual_seed(5)
    n = 30
    pts = torch.randn(1, n, 3, generator=g, dtype=torch.float64) * 0.06
    nrm = torch.nn.functional.normalize(torch.randn(1, n, 3, generator=g, dtype=torch.float64), dim=-1)
    rad = torch.rand(1, n, generator=g, dtype=torch.float64) * 0.04 + 0.01
    pts, nrm, rad = (torch.cat([t, t], 1) for t in (pts, nrm, rad))  # exact duplicates: ties
    lengths = torch.tensor([2 * n])
    w2c = some_views(1, 0.3, views=(2, 25), dtype=torch.float64)
    for max_r in (64.0, 9.0):
        kw = dict(image_size=48, focal=70.0, oriented=oriented, max_radius_px=max_r)
        ref = rasterize_surfels_naive(pts, nrm, rad, lengths, w2c, **kw)
        assert int(ref.max()) < n  # the first copy wins every tie
        assert torch.equal(rasterize_surfels(pts, nrm, rad, lengths, w2c, backend="numba", **kw), ref)
        f32 = [t.float() for t in (pts, nrm, rad)]
        ref32 = rasterize_surfels_naive(*f32, lengths, w2c.float(), **kw)
        assert torch.equal(rasterize_surfels(*f32, lengths, w2c.float(), backend="numba", **kw), ref32)


def test_numba_threads_and_backend_arguments():
    pts, nrm, rad, lengths = random_surfels(B=2, N=200, seed=7)
    w2c = some_views(2, 0.3)
    kw = dict(image_size=40, focal=44.0)
    one = rasterize_surfels(pts, nrm, rad, lengths, w2c, backend="numba", **kw)
    n = torch.get_num_threads()
    torch.set_num_threads(3)  # the numba backend renders the views on torch's thread count
    try:
        assert torch.equal(rasterize_surfels(pts, nrm, rad, lengths, w2c, backend="numba", **kw), one)
    finally:
        torch.set_num_threads(n)
    assert torch.equal(rasterize_surfels(pts, nrm, rad, lengths, w2c, backend="torch", **kw), one)
    with pytest.raises(ValueError, match="backend"):
        rasterize_surfels(pts, nrm, rad, lengths, w2c, backend="opengl", **kw)
    with pytest.raises(TypeError, match="float32 or float64"):
        rasterize_surfels(pts.half(), nrm.half(), rad.half(), lengths, w2c, backend="numba", **kw)


def test_numba_depth_ties():
    """Face-on disks at the same depth have bit-identical fragment depths: the smaller index must win."""
    xs = torch.tensor([0.3, 0.0, 0.18, -0.25, -0.1, 0.22])
    pts = torch.stack([xs, 0.05 * torch.arange(6.0) - 0.1, torch.ones(6)], -1)[None].double()
    nrm = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64).expand(1, 6, 3)
    rad = torch.full((1, 6), 0.3, dtype=torch.float64)
    w2c = torch.eye(4, dtype=torch.float64).expand(1, 1, 4, 4)
    for oriented in (True, False):
        kw = dict(image_size=64, focal=64.0, oriented=oriented)
        ref = rasterize_surfels_naive(pts, nrm, rad, torch.tensor([6]), w2c, **kw)
        assert set(ref.unique().tolist()) >= {0, 1}
        for dtype in (torch.float64, torch.float32):
            args = (pts.to(dtype), nrm.to(dtype), rad.to(dtype), torch.tensor([6]), w2c.to(dtype))
            assert torch.equal(rasterize_surfels(*args, backend="numba", **kw), ref)


@pytest.mark.parametrize("oriented", [True, False])
def test_numba_equals_torch_many_fragments(oriented):
    """Millions of fragments (many of them near a disk's edge or a depth tie), numba against torch."""
    pts, nrm, rad, lengths = random_surfels(B=3, N=2000, lengths=[2000, 1500, 900], scale=0.05, seed=21)
    rad = rad * 0.5
    w2c = some_views(3, 0.25, views=(0, 5, 11, 17, 23, 29, 35, 39))
    kw = dict(image_size=72, focal=80.0, oriented=oriented)
    out = rasterize_surfels(pts, nrm, rad, lengths, w2c, backend="numba", **kw)
    assert torch.equal(out, rasterize_surfels(pts, nrm, rad, lengths, w2c, backend="torch", **kw))
