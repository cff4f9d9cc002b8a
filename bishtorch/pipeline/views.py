"""Virtual views around a centred cloud (bish_spec.md sections 3.1 and 3.2).

Conventions (shared with :mod:`bishtorch.ops.rasterize`):

- A view is a camera-to-world rotation ``R`` ([3, 3]); the camera sits at ``R @ (0, 0, -rho)`` and
  looks along its own ``+z`` axis, i.e. at the origin (the cloud's bounding-box centre). The camera
  ``x`` axis runs along image columns (``u``, to the right) and ``y`` along image rows (``v``,
  downwards); no vertical flip.
- ``R = Rz(theta_z) @ Ry(theta_y)`` for every pattern, so the camera ``y`` axis (image "down") is always
  ``(-sin theta_z, cos theta_z, 0)``: horizontal, perpendicular to the world ``z`` axis (the polar axis
  of the grid). At the equator (``theta_y = 90``) the world ``+z`` axis points to the image's left
  (towards column 0).

Patterns:

- ``"grid"`` (the released code, ``K_vv = 40``): ``theta_y`` in {0, 45, 90, 135, 180} (outer loop),
  ``theta_z`` in {0, 45, ..., 315} (inner loop); view index = ``8 * iy + iz``. The 8
  views at ``theta_y = 0`` (and at 180) share one camera position and differ by in-plane 45-degree
  rotations. Other angle lists give other grids: the same rule (one step for both angles, poles included)
  at 60 degrees gives 4 x 6 = 24 views and at 36 degrees 6 x 10 = 60, the paper's other two view counts
  (``configs/views/grid24.yaml``, ``grid60.yaml``).
- ``"fibonacci"`` (any ``num_views``, e.g. 24 or 60 for the paper's Table II): a Fibonacci lattice of
  viewing directions ``d_k = R_k e_z`` with ``cos theta_y = 1 - (2k + 1) / K`` and
  ``theta_z = k * pi * (3 - sqrt(5)) mod 2 pi``, ``k = 0..K-1`` (from the ``+z`` viewing direction,
  i.e. the camera below the object, to ``-z``); same in-plane convention as the grid. Near-uniform on
  the sphere, no duplicated poles.
"""

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from bishtorch.checks import check_at_least, check_choice, check_int_arg, check_tensor
from bishtorch.errors import InputError

__all__ = [
    "ViewsCfg",
    "view_angles",
    "view_rotations",
    "camera_poses",
    "invert_rigid",
    "cloud_frame",
    "camera_distance",
]


@dataclass
class ViewsCfg:
    """Virtual view pattern.

    Attributes:
        kind: ``"grid"`` (the released code's 5 elevations x 8 azimuths) or ``"fibonacci"``.
        num_views: number of views for ``"fibonacci"``; for ``"grid"`` None or the grid's size.
        grid_theta_y_deg: elevations of the grid, outer loop (degrees).
        grid_theta_z_deg: azimuths of the grid, inner loop (degrees).
    """

    kind: str = "grid"
    num_views: int | None = None
    grid_theta_y_deg: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0, 180.0)
    grid_theta_z_deg: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)

    def __post_init__(self):
        check_choice("kind", self.kind, ("grid", "fibonacci"))
        check_at_least(self, 1, "num_views")


def view_angles(cfg: ViewsCfg) -> Tensor:
    """Angles ``(theta_y, theta_z)`` of each view, in radians.

    Args:
        cfg: the view pattern.

    Returns:
        ``[V, 2]`` float64 ``(theta_y, theta_z)`` in view order.
    """
    if cfg.kind == "grid":
        ty = torch.tensor(cfg.grid_theta_y_deg, dtype=torch.float64)
        tz = torch.tensor(cfg.grid_theta_z_deg, dtype=torch.float64)
        if cfg.num_views is not None and cfg.num_views != len(ty) * len(tz):
            raise ValueError(f"grid has {len(ty) * len(tz)} views, num_views={cfg.num_views}")
        ang = torch.stack(torch.meshgrid(ty, tz, indexing="ij"), -1).reshape(-1, 2)  # theta_y outer
        return torch.deg2rad(ang)
    if cfg.kind == "fibonacci":
        k_vv = cfg.num_views
        if k_vv is None or k_vv < 1:
            raise ValueError("fibonacci views need num_views >= 1")
        k = torch.arange(k_vv, dtype=torch.float64)
        cos_ty = 1.0 - (2.0 * k + 1.0) / k_vv
        ty = torch.arccos(cos_ty.clamp(-1.0, 1.0))
        tz = torch.remainder(k * (math.pi * (3.0 - math.sqrt(5.0))), 2.0 * math.pi)
        return torch.stack([ty, tz], -1)
    raise ValueError(f"unknown view kind {cfg.kind!r} (expected 'grid' or 'fibonacci')")


def _rot_zy(theta_y: Tensor, theta_z: Tensor) -> Tensor:
    """``Rz(theta_z) @ Ry(theta_y)`` for ``[V]`` angles -> ``[V, 3, 3]``."""
    cy, sy, cz, sz = theta_y.cos(), theta_y.sin(), theta_z.cos(), theta_z.sin()
    zero = torch.zeros_like(cy)
    # Rz @ Ry = [[cz*cy, -sz, cz*sy], [sz*cy, cz, sz*sy], [-sy, 0, cy]]
    rows = [
        torch.stack([cz * cy, -sz, cz * sy], -1),
        torch.stack([sz * cy, cz, sz * sy], -1),
        torch.stack([-sy, zero, cy], -1),
    ]
    return torch.stack(rows, -2)


def view_rotations(cfg: ViewsCfg) -> Tensor:
    """Camera-to-world rotations of the views, ``R = Rz(theta_z) @ Ry(theta_y)``.

    Args:
        cfg: the view pattern.

    Returns:
        ``[V, 3, 3]`` float64 rotations, in view order (grid: ``theta_y`` outer, ``theta_z`` inner).

    Example:
        >>> view_rotations(ViewsCfg()).shape
        torch.Size([40, 3, 3])
    """
    ang = view_angles(cfg)
    return _rot_zy(ang[:, 0], ang[:, 1])


def camera_poses(rotations: Tensor, rho: Tensor) -> Tensor:
    """Camera-to-world poses: camera at ``R @ (0, 0, -rho)``, looking along its ``+z`` at the origin.

    Args:
        rotations: ``[V, 3, 3]`` camera-to-world rotations.
        rho: ``[B]`` camera distances (same unit as the cloud).

    Returns:
        ``[B, V, 4, 4]`` homogeneous camera-to-world transforms, dtype and device of ``rho``.
    """
    rot = rotations.to(device=rho.device, dtype=rho.dtype)  # [V, 3, 3]
    B, V = rho.shape[0], rot.shape[0]
    poses = torch.zeros(B, V, 4, 4, device=rho.device, dtype=rho.dtype)
    poses[:, :, :3, :3] = rot
    poses[:, :, :3, 3] = -rho[:, None, None] * rot[None, :, :, 2]  # [B, V, 3]
    poses[:, :, 3, 3] = 1.0
    return poses


def invert_rigid(poses: Tensor) -> Tensor:
    """Inverse of rigid transforms ``[R t; 0 1]`` -> ``[R^T -R^T t; 0 1]``.

    Args:
        poses: ``[*, 4, 4]`` rigid transforms.

    Returns:
        ``[*, 4, 4]`` their inverses (e.g. camera-to-world -> world-to-camera).
    """
    rt = poses[..., :3, :3].transpose(-1, -2)
    out = torch.zeros_like(poses)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -(rt @ poses[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def cloud_frame(points: Tensor, lengths: Tensor) -> tuple[Tensor, Tensor]:
    """Bounding-box centre and half diagonal of each cloud (bish_spec.md section 3.1).

    Args:
        points: ``[B, N, 3]`` padded points.
        lengths: ``[B]`` number of valid points; padding is ignored.

    Returns:
        ``center [B, 3]`` (centre of the axis-aligned bounding box) and ``r_bb [B]`` (norm of the
        per-axis maxima after centring = half the box diagonal). Empty clouds give 0 and 0.
    """
    dims: dict = {}
    check_tensor("points", points, ("B", "N", 3), "float", dims=dims)
    check_tensor("lengths", lengths, ("B",), "int", dims=dims, low=0, high=dims["N"])
    B, N, _ = points.shape
    valid = (torch.arange(N, device=points.device)[None, :] < lengths[:, None])[..., None]  # [B, N, 1]
    inf = torch.finfo(points.dtype).max
    lo = torch.where(valid, points, inf).amin(1)  # [B, 3]
    hi = torch.where(valid, points, -inf).amax(1)  # [B, 3]
    nonempty = (lengths > 0)[:, None]
    lo = torch.where(nonempty, lo, 0.0)
    hi = torch.where(nonempty, hi, 0.0)
    center = (lo + hi) * 0.5
    r_bb = torch.linalg.vector_norm(hi - center, dim=-1)
    return center, r_bb


def camera_distance(r_bb: Tensor | float, focal: float, image_size: int) -> Tensor | float:
    """Camera distance ``rho = 1.1 * r_bb * f / (0.45 * W)`` (= 2.444 ``r_bb`` for ``f = W``).

    Args:
        r_bb: ``[B]`` (or a float) half diagonals of the bounding boxes.
        focal: focal length in pixels.
        image_size: image width ``W`` (= height) in pixels.

    Returns:
        ``[B]`` distances (or a float), same unit as ``r_bb``.
    """
    check_int_arg("image_size", image_size, 1)
    if not focal > 0:
        raise InputError(f"focal: expected a number > 0, got {focal!r}")
    return r_bb * (1.1 * focal / (0.45 * image_size))
