"""Pinhole depth camera: intrinsics, pixel rays, projection and back-projection.

Conventions: optical frame (``z`` forward, ``x`` right, ``y`` down); pixel ``(u, v)`` = (column, row) has its
centre at the continuous image coordinate ``(u + 0.5, v + 0.5)`` (Open3D's ``create_rays_pinhole``
convention), so a centred principal point is ``(W / 2, H / 2)``. Depth is the ``z`` coordinate in the camera
frame (metres), ``0`` = no return. Poses are camera-to-world ``[4, 4]`` (``world <- camera``).
"""

import math
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor


@dataclass(frozen=True)
class CameraCfg:
    """Depth camera settings; the defaults model an Orbbec Astra-S (see ``configs/camera/astra_s.yaml``).

    Attributes:
        width, height: image size [px].
        fx, fy: focal lengths [px].
        cx, cy: principal point [px, continuous coordinates; pixel centres at ``u + 0.5``].
        min_range, max_range: valid depth interval [m]; returns outside it are dropped.
        baseline: projector-camera baseline [m] (used by the disparity quantisation of the noise model).
    """

    width: int = 640
    height: int = 480
    fx: float = 570.3
    fy: float = 570.3
    cx: float = 320.0
    cy: float = 240.0
    min_range: float = 0.4
    max_range: float = 2.0
    baseline: float = 0.075

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise ValueError("width, height, fx, fy must be positive")
        if not 0 <= self.min_range < self.max_range:
            raise ValueError(f"need 0 <= min_range < max_range, got {self.min_range}, {self.max_range}")

    @property
    def fov_x_deg(self) -> float:
        """Horizontal field of view [deg] (principal point assumed centred)."""
        return math.degrees(2 * math.atan(self.width / (2 * self.fx)))

    @property
    def fov_y_deg(self) -> float:
        """Vertical field of view [deg]."""
        return math.degrees(2 * math.atan(self.height / (2 * self.fy)))

    @classmethod
    def from_fov(cls, width: int, height: int, fov_x_deg: float, fov_y_deg: float | None = None,
                 **kw) -> "CameraCfg":
        """Centred camera with the given field(s) of view (square pixels when ``fov_y_deg`` is None)."""
        fx = width / (2 * math.tan(math.radians(fov_x_deg) / 2))
        fy = fx if fov_y_deg is None else height / (2 * math.tan(math.radians(fov_y_deg) / 2))
        return cls(width=width, height=height, fx=fx, fy=fy, cx=width / 2, cy=height / 2, **kw)

    def intrinsic_matrix(self, dtype: torch.dtype = torch.float64, device=None) -> Tensor:
        """``[3, 3]`` pinhole matrix ``K``."""
        return torch.tensor([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]],
                            dtype=dtype, device=device)


def load_camera_cfg(path: str | Path) -> CameraCfg:
    """Read a ``configs/camera/*.yaml`` file into a :class:`CameraCfg` (unknown keys are errors)."""
    import yaml

    from bishtorch.config.convert import build

    return build(CameraCfg, yaml.safe_load(Path(path).read_text()))


def pixel_rays(cfg: CameraCfg, dtype: torch.dtype = torch.float32, device=None) -> Tensor:
    """Ray directions through the pixel centres, camera frame, scaled to ``z = 1``.

    Returns:
        ``[H, W, 3]``; ``depth[..., None] * rays`` is the back-projected point.
    """
    u = torch.arange(cfg.width, dtype=dtype, device=device) + 0.5
    v = torch.arange(cfg.height, dtype=dtype, device=device) + 0.5
    x = ((u - cfg.cx) / cfg.fx).expand(cfg.height, cfg.width)
    y = ((v - cfg.cy) / cfg.fy).unsqueeze(1).expand(cfg.height, cfg.width)
    return torch.stack([x, y, torch.ones_like(x)], dim=-1)


def project(points: Tensor, cfg: CameraCfg) -> tuple[Tensor, Tensor]:
    """Camera-frame points -> continuous pixel coordinates.

    Args:
        points: ``[*, 3]`` points in the camera frame.
        cfg: the camera.

    Returns:
        ``(uv [*, 2], z [*])``: ``uv = (fx x / z + cx, fy y / z + cy)`` (pixel ``(u, v)`` covers
        ``[u, u + 1) x [v, v + 1)``), and the depth; points with ``z <= 0`` get ``uv = nan``.
    """
    z = points[..., 2]
    zs = torch.where(z > 0, z, torch.full_like(z, float("nan")))
    uv = torch.stack([cfg.fx * points[..., 0] / zs + cfg.cx, cfg.fy * points[..., 1] / zs + cfg.cy], dim=-1)
    return uv, z


def backproject(depth: Tensor, cfg: CameraCfg) -> Tensor:
    """Depth image(s) -> camera-frame points at the pixel centres.

    Args:
        depth: ``[*, H, W]`` z-depth [m] (``0`` = no return, back-projected to the origin).
        cfg: the camera.

    Returns:
        ``[*, H, W, 3]`` points, same dtype / device as ``depth``.
    """
    if tuple(depth.shape[-2:]) != (cfg.height, cfg.width):
        raise ValueError(f"depth is {tuple(depth.shape[-2:])}, camera is {(cfg.height, cfg.width)}")
    return depth.unsqueeze(-1) * pixel_rays(cfg, depth.dtype, depth.device)


def transform_points(T: Tensor, points: Tensor) -> Tensor:
    """Apply rigid transforms: ``T [*, 4, 4]`` to ``points [*, ..., 3]`` (``T`` broadcast over the middle)."""
    lead = T.shape[:-2]
    p = points.reshape(*lead, -1, 3)
    out = p @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]
    return out.reshape(points.shape)


def look_at(eye: Tensor, target: Tensor, up: Tensor | None = None) -> Tensor:
    """Camera-to-world poses in the optical convention looking from ``eye`` to ``target``.

    Image ``y`` (down) is as close as possible to ``-up``; ``x`` (right) = ``z x up`` normalised.

    Args:
        eye, target: ``[*, 3]`` positions.
        up: ``[3]`` world up (default ``+z``); must not be parallel to the viewing direction.

    Returns:
        ``[*, 4, 4]`` poses ``world <- camera``.
    """
    if up is None:
        up = torch.tensor([0.0, 0.0, 1.0], dtype=eye.dtype, device=eye.device)
    z = torch.nn.functional.normalize(target - eye, dim=-1)
    x = torch.linalg.cross(z, up.expand_as(z), dim=-1)
    if bool((x.norm(dim=-1) < 1e-9).any()):
        raise ValueError("viewing direction parallel to 'up'")
    x = torch.nn.functional.normalize(x, dim=-1)
    y = torch.linalg.cross(z, x, dim=-1)
    T = torch.zeros(*eye.shape[:-1], 4, 4, dtype=eye.dtype, device=eye.device)
    T[..., :3, 0], T[..., :3, 1], T[..., :3, 2], T[..., :3, 3] = x, y, z, eye
    T[..., 3, 3] = 1.0
    return T
