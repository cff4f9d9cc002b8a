"""Render stage: the spec's rendering invariants (bish_spec.md section 12, items 22-24) and the frame."""

import math

import pytest
import torch

from bishtorch.pipeline.render import RenderCfg, label_images, render_views, silhouettes
from bishtorch.pipeline.views import ViewsCfg, invert_rigid
from bishtorch.structures import CloudBatch, SurfelCloud
from bishtorch.testing.samples import blob_cloud
from tests.conftest import one_torch_thread

_one_thread = pytest.fixture(autouse=True, scope="module")(one_torch_thread)


FEW_VIEWS = ViewsCfg(kind="fibonacci", num_views=10)


def _rotate_silhouette(sil, theta):
    """``out(q) = sil(Rz(theta) q)`` about the image centre, nearest pixel (pixel centres at +0.5)."""
    H, W = sil.shape
    r, c = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64),
                          indexing="ij")
    qx, qy = c + 0.5 - W / 2, r + 0.5 - H / 2
    sx = math.cos(theta) * qx - math.sin(theta) * qy + W / 2
    sy = math.sin(theta) * qx + math.cos(theta) * qy + H / 2
    ci, ri = torch.floor(sx).long(), torch.floor(sy).long()
    inside = (ci >= 0) & (ci < W) & (ri >= 0) & (ri < H)
    out = torch.zeros_like(sil)
    out[inside] = sil[ri[inside], ci[inside]]
    return out


def _iou(a, b):
    return float((a & b).sum()) / max(1, float((a | b).sum()))


@pytest.fixture(scope="module")
def small_batch():
    return CloudBatch.from_clouds([blob_cloud(600, seed=1),
                                   blob_cloud(350, seed=2, semi_axes=(0.05, 0.08, 0.06))])


def test_render_shapes_and_frame(device, small_batch):
    batch = CloudBatch(*(t.to(device) for t in small_batch))
    res = render_views(batch, ViewsCfg(), RenderCfg(image_size=48))
    assert res.index.shape == (2, 40, 48, 48) and res.index.dtype == torch.int64
    assert res.poses.shape == (2, 40, 4, 4) and res.center.shape == (2, 3) and res.r_bb.shape == (2,)
    assert res.index.device.type == device.type
    assert int(res.index[1].max()) < 350  # only valid points of the shorter cloud
    assert (silhouettes(res.index).flatten(2).any(-1)).all()  # every view sees the object
    # poses are in the input frame: each camera looks at the bounding-box centre from rho
    w2c = invert_rigid(res.poses)
    centre_cam = (w2c[..., :3, :3] @ res.center[:, None, :, None])[..., 0] + w2c[..., :3, 3]
    rho = res.r_bb * 1.1 / 0.45
    torch.testing.assert_close(centre_cam[..., 2], rho[:, None].expand(2, 40), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(centre_cam[..., :2], torch.zeros(2, 40, 2, device=device), atol=1e-5, rtol=0)
    lab = label_images(res.index, batch.labels)
    assert set(lab.unique().tolist()) <= {-1, 0, 1, 2}
    assert torch.equal(lab >= 0, res.index >= 0)


def test_silhouettes_inside_image_with_margin(small_batch):
    W = 64
    res = render_views(small_batch, ViewsCfg(), RenderCfg(image_size=W))
    sil = silhouettes(res.index)
    r, c = torch.meshgrid(torch.arange(W) + 0.5, torch.arange(W) + 0.5, indexing="ij")
    dist = ((r - W / 2) ** 2 + (c - W / 2) ** 2).sqrt()  # [H, W]
    for b in range(2):
        # bounding sphere: f r_bb / sqrt(rho^2 - r_bb^2) = 0.448 W; plus the largest sprite and a pixel
        rp = float(W * small_batch.radii[b].max() / (res.r_bb[b] * (1.1 / 0.45 - 1)))
        assert float(dist[sil[b].any(0)].max()) <= 0.45 * W + rp + 1.0
        border = sil[b][:, [0, -1], :].any() or sil[b][:, :, [0, -1]].any()
        assert not border


def test_translation_invariance():
    cloud = blob_cloud(500, seed=3, quantum=2.0**-10)
    moved = SurfelCloud("m", "blob", cloud.points + torch.tensor([0.375, -1.25, 0.5]), cloud.normals,
                        cloud.radii, cloud.labels)
    cfg = RenderCfg(image_size=48)
    a = render_views(CloudBatch.from_clouds([cloud]), FEW_VIEWS, cfg)
    b = render_views(CloudBatch.from_clouds([moved]), FEW_VIEWS, cfg)
    assert torch.equal(a.index, b.index)  # exact: all coordinates are dyadic
    torch.testing.assert_close(b.poses[..., :3, 3] - a.poses[..., :3, 3],
                               torch.tensor([0.375, -1.25, 0.5]).expand(1, 10, 3))


@pytest.mark.parametrize("scale", [2.0, 0.5])
def test_scale_invariance_clean_mode_exact(scale, small_batch):
    # points and radii scaled by a power of two: every float operation scales exactly
    big = small_batch._replace(points=small_batch.points * scale, radii=small_batch.radii * scale)
    cfg = RenderCfg(image_size=48, mode="clean")
    a = render_views(small_batch, FEW_VIEWS, cfg)
    b = render_views(big, FEW_VIEWS, cfg)
    assert torch.equal(a.index, b.index)


def test_scale_invariance_approximate(small_batch):
    big = small_batch._replace(points=small_batch.points * 1.7, radii=small_batch.radii * 1.7)
    cfg = RenderCfg(image_size=48, mode="clean")
    a = silhouettes(render_views(small_batch, FEW_VIEWS, cfg).index)
    b = silhouettes(render_views(big, FEW_VIEWS, cfg).index)
    assert _iou(a, b) > 0.99


def test_fidelity_near_plane_quirk():
    # r_bb ~ 4 cm: rho ~ 0.1 m, so the 0.1 m near plane of the released code eats the front half
    tiny = CloudBatch.from_clouds([blob_cloud(400, seed=4, semi_axes=(0.03, 0.025, 0.02), radius=0.004)])
    views = ViewsCfg(kind="fibonacci", num_views=12)
    fid = render_views(tiny, views, RenderCfg(image_size=48)).index
    clean = render_views(tiny, views, RenderCfg(image_size=48, mode="clean")).index
    same = (fid == clean) & (clean >= 0)
    assert int(same.sum()) < 0.5 * int((clean >= 0).sum())  # mostly back points show through
    with pytest.raises(ValueError):
        render_views(tiny, views, RenderCfg(mode="pretty"))


@pytest.mark.parametrize("first", [0, 32])  # theta_y = 0 and theta_y = 180
def test_pole_views_are_in_plane_rotations(first):
    batch = CloudBatch.from_clouds([blob_cloud(800, seed=5, semi_axes=(0.10, 0.04, 0.06))])
    sil = silhouettes(render_views(batch, ViewsCfg(), RenderCfg(image_size=64)).index)[0]  # [40, H, W]
    ref = sil[first]
    assert not torch.equal(sil[first], sil[16])  # sanity: the equator differs from the pole
    sign = 1.0 if first == 0 else -1.0  # Ry(180) flips the camera x axis, hence the sense of rotation
    for k in range(1, 8):
        theta = sign * math.radians(45 * k)
        rot = _rotate_silhouette(ref, theta)
        assert _iou(sil[first + k], rot) > (0.97 if k % 2 == 0 else 0.9), k
        if k == 1:  # the images do differ: BiSH is not rotation invariant
            assert _iou(sil[first + k], ref) < 0.9


def test_chunked_calls_equal_one_call(small_batch):
    a = render_views(small_batch, ViewsCfg(kind="fibonacci", num_views=7), RenderCfg(image_size=32))
    b = render_views(small_batch, ViewsCfg(kind="fibonacci", num_views=7),
                     RenderCfg(image_size=32, max_clouds_per_call=1, depth_passes=1))
    assert torch.equal(a.index, b.index)
