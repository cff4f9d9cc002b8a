"""Automatic canonical orientation of a cloud (an extra setting; the paper runs the models as distributed).

BiSH is not rotation invariant and the PSB models are not all consistently oriented. :func:`canonical_frame`
rotates a cloud into its principal axes, using the points only (never labels): the axis of largest variance
becomes x, the next y; each axis points towards the side with the larger third moment (skewness), and
``z = x cross y`` keeps the frame right-handed. Rotation is about the centroid, which stays where it was.
"""

import torch
from torch import Tensor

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
