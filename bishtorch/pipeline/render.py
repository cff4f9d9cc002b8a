"""Render stage: centre each cloud, place the virtual cameras, render index images of all views.

One batched call of :func:`bishtorch.ops.rasterize.rasterize_surfels` renders every (cloud, view)
pair; clouds are chunked only to bound memory (``RenderCfg.max_clouds_per_call``).
"""

from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.checks import check_at_least, check_choice, check_positive, check_setting
from bishtorch.errors import InputTypeError
from bishtorch.ops.rasterize import label_images, rasterize_surfels, silhouettes
from bishtorch.pipeline.views import (
    ViewsCfg,
    camera_distance,
    camera_poses,
    cloud_frame,
    invert_rigid,
    view_rotations,
)
from bishtorch.structures import CloudBatch

__all__ = ["RenderCfg", "RenderResult", "render_views", "label_images", "silhouettes"]


@dataclass
class RenderCfg:
    """Renderer settings (bish_spec.md sections 2.2, 3.3 and ambiguity A4).

    Attributes:
        image_size: ``W = H`` in pixels (paper: 256).
        focal: focal length in pixels; ``None`` means ``image_size`` (paper: ``f_g = w_g``).
        near, far: depth range of surfel centres. ``"fidelity"`` mode: metres, as the released code
            (0.1 m hard-coded near plane, 5 m far plane). ``"clean"`` mode: multiples of each cloud's
            ``r_bb`` (defaults below then mean ``0.1 r_bb`` .. ``5 r_bb``, no near-plane clipping
            since the nearest surface is at least ``1.444 r_bb`` away).
        normal_eps: grazing threshold on ``|n . p_cam|``; metres in fidelity mode (code: 0.01),
            multiples of ``r_bb`` in clean mode.
        oriented: true oriented disks (code) or screen-space disks.
        cull_backfaces: back-face culling (code: off for batch processing and dataset creation).
        mode: ``"fidelity"`` (absolute-unit constants) or ``"clean"`` (scale-invariant constants).
        max_radius_px: clamp of the sprite half side.
        max_clouds_per_call: clouds per kernel call (``None`` = all; bounds the ``[B V H W]`` buffers).
        depth_passes: depth layers of the torch kernel's exact occlusion culling (1 = off; same images).
        num_workers: torch kernel on CPU only: threads drawing disjoint blocks of views (same images; see
            :func:`bishtorch.ops.rasterize.rasterize_surfels`). On CPU the numba kernel runs by default and
            uses torch's thread count; these two settings then do not apply.
    """

    image_size: int = 256
    focal: float | None = None
    near: float = 0.1
    far: float = 5.0
    normal_eps: float = 0.01
    oriented: bool = True
    cull_backfaces: bool = False
    mode: str = "fidelity"
    max_radius_px: float = 64.0
    max_clouds_per_call: int | None = None
    depth_passes: int = 2
    num_workers: int = 1

    def __post_init__(self):
        check_at_least(self, 8, "image_size")
        check_at_least(self, 1, "max_clouds_per_call", "depth_passes", "num_workers")
        check_at_least(self, 0, "near")
        check_positive(self, "focal", "max_radius_px", "normal_eps")
        check_setting("far", self.far, self.far > self.near, f"a number > near={self.near}")
        check_choice("mode", self.mode, ("fidelity", "clean"))


class RenderResult(NamedTuple):
    """Output of :func:`render_views`.

    Attributes:
        index: ``[B, V, H, W]`` int64 visible point index (into the batch's padded clouds), ``-1`` empty.
        poses: ``[B, V, 4, 4]`` camera-to-world poses in the **input** frame of each cloud (the
            centring translation included).
        center: ``[B, 3]`` bounding-box centres (the camera target).
        r_bb: ``[B]`` bounding-box half diagonals.
    """

    index: Tensor
    poses: Tensor
    center: Tensor
    r_bb: Tensor


def render_views(batch: CloudBatch, views_cfg: ViewsCfg, cfg: RenderCfg) -> RenderResult:
    """Render the index images of every cloud of a batch from every view.

    Each cloud is translated so that its bounding-box centre is the origin, the cameras are placed at
    ``rho = 1.1 r_bb f / (0.45 W)`` (bish_spec.md section 3.2) and all views are rendered at once.

    Args:
        batch: padded clouds (points, normals, radii, lengths).
        views_cfg: the view pattern (:class:`bishtorch.pipeline.views.ViewsCfg`).
        cfg: renderer settings.

    Returns:
        :class:`RenderResult`; device and float dtype follow ``batch.points``.
    """
    if not isinstance(batch, CloudBatch):
        raise InputTypeError(f"batch: expected a CloudBatch (CloudBatch.from_clouds), got {type(batch).__name__}")
    if not isinstance(views_cfg, ViewsCfg) or not isinstance(cfg, RenderCfg):
        raise InputTypeError(f"views_cfg, cfg: expected ViewsCfg and RenderCfg, got {type(views_cfg).__name__} and "
                             f"{type(cfg).__name__}")
    check_choice("render mode", cfg.mode, ("fidelity", "clean"))
    pts, lengths = batch.points, batch.lengths.to(batch.points.device)
    B, N, _ = pts.shape
    W = int(cfg.image_size)
    f = float(cfg.focal) if cfg.focal is not None else float(W)
    center, r_bb = cloud_frame(pts, lengths)  # [B, 3], [B]
    centred = pts - center[:, None, :]
    rho = camera_distance(r_bb, f, W)  # [B]
    rot = view_rotations(views_cfg)  # [V, 3, 3] float64
    poses_c = camera_poses(rot.to(pts.dtype), rho)  # [B, V, 4, 4], centred frame
    w2c = invert_rigid(poses_c)
    if cfg.mode == "clean":
        near, far, eps = cfg.near * r_bb, cfg.far * r_bb, cfg.normal_eps * r_bb
    else:
        near, far, eps = cfg.near, cfg.far, cfg.normal_eps
    step = B if not cfg.max_clouds_per_call else max(1, int(cfg.max_clouds_per_call))
    chunks = []
    for b0 in range(0, B, step):
        sl = slice(b0, min(b0 + step, B))
        nr, fr, ep = (v[sl] if isinstance(v, Tensor) else v for v in (near, far, eps))
        chunks.append(rasterize_surfels(
            centred[sl], batch.normals[sl], batch.radii[sl], lengths[sl], w2c[sl], W, f,
            near=nr, far=fr, oriented=cfg.oriented, cull_backfaces=cfg.cull_backfaces,
            normal_eps=ep, max_radius_px=cfg.max_radius_px, depth_passes=cfg.depth_passes,
            num_workers=cfg.num_workers,
        ))
    index = torch.cat(chunks, 0) if len(chunks) > 1 else chunks[0]
    poses = poses_c.clone()
    poses[:, :, :3, 3] += center[:, None, :]
    return RenderResult(index=index, poses=poses, center=center, r_bb=r_bb)
