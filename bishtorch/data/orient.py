"""Automatic canonical orientation of a cloud (an extra setting; the paper runs the models as distributed).

BiSH is not rotation invariant and the PSB models are not all consistently oriented. :func:`canonical_frame`
rotates a cloud into its principal axes, using the points only (never labels): the axis of largest variance
becomes x, the next y; each axis points towards the side with the larger third moment (skewness), and
``z = x cross y`` keeps the frame right-handed. Rotation is about the centroid, which stays where it was.

:func:`yaw_cloud` turns a cloud about the vertical axis (the pose-robustness protocol, ``protocol.yaw_deg``, and
the segmenter's yaw search, ``bish.yaw_search_deg``).
"""

import math

import torch
from torch import Tensor

from bishtorch.errors import InputError
from bishtorch.structures import SurfelCloud


def canonical_rotation(points: Tensor) -> Tensor:
    """``[3, 3]`` rotation ``R`` (rows = the new axes) of the principal frame of ``points [N, 3]``.

    Computed in float64; returned in the points' dtype. ``p' = (p - mean) R^T + mean``.
    """
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 3:
        raise ValueError(f"canonical_rotation: need [N >= 3, 3] points, got {tuple(points.shape)}")
    p = points.double()
    c = p - p.mean(0)
    evals, evecs = torch.linalg.eigh(c.T @ c / len(p))           # ascending eigenvalues
    axes = evecs.flip(1).T                                         # rows: largest variance first
    skew = ((c @ axes.T) ** 3).sum(0)                              # [3]
    sign = torch.where(skew[:2] < 0, -1.0, 1.0).to(p)
    x, y = axes[0] * sign[0], axes[1] * sign[1]
    return torch.stack([x, y, torch.linalg.cross(x, y)]).to(points.dtype)


def canonical_frame(cloud: SurfelCloud) -> SurfelCloud:
    """The cloud rotated into its principal frame (points and normals; radii and labels unchanged)."""
    R = canonical_rotation(cloud.points)
    mean = cloud.points.mean(0)
    return SurfelCloud(cloud.name, cloud.category, (cloud.points - mean) @ R.T + mean, cloud.normals @ R.T,
                       cloud.radii, cloud.labels, cloud.label_names)


def yaw_rotation(deg: float, dtype: torch.dtype = torch.float32, device=None) -> Tensor:
    """``[3, 3]`` rotation by ``deg`` degrees about the world ``+z`` axis (counter-clockwise seen from ``+z``).

    ``+z`` is the polar axis of the view grid (:mod:`bishtorch.pipeline.views`): a turn by a multiple of the grid's
    azimuth step maps its views onto its views.
    """
    a = torch.deg2rad(torch.tensor(float(deg), dtype=torch.float64))
    c, s = float(a.cos()), float(a.sin())
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=dtype, device=device)


def yaw_cloud(cloud: SurfelCloud, deg: float) -> SurfelCloud:
    """The cloud turned by ``deg`` degrees about the vertical (``+z``) axis through its bounding-box centre.

    Points ``[N, 3]`` and normals ``[N, 3]`` turn; radii, labels and the point order stay, so index images of the
    turned cloud index the same points. ``deg == 0`` returns ``cloud`` itself.
    """
    if not math.isfinite(deg):
        raise InputError(f"yaw_cloud: deg: expected a finite angle, got {deg}")
    if deg == 0:
        return cloud
    R = yaw_rotation(deg, cloud.points.dtype, cloud.points.device)
    p = cloud.points
    centre = (p.amin(0) + p.amax(0)) / 2 if len(p) else torch.zeros(3, dtype=p.dtype, device=p.device)
    return SurfelCloud(cloud.name, cloud.category, (p - centre) @ R.T + centre, cloud.normals @ R.T, cloud.radii,
                       cloud.labels, cloud.label_names)
