"""Plain containers shared by the data layer, the renderer and BiSH-PA.

Axis vocabulary used in shapes throughout the package:

| axis | meaning |
| --- | --- |
| ``B`` | batch of clouds |
| ``N`` | points (padded maximum) |
| ``V`` | views |
| ``H W`` | image rows, columns |
| ``M`` | bank (dataset) images |
| ``K`` | slabs (or top-k) |
| ``L`` | part labels |
| ``C`` | categories |
| ``*`` | extra leading dimensions |

Conventions: images are ``[row, col]`` with row 0 at the top; index images hold the id of the visible
point or ``-1`` for background; label images hold the part label id or ``-1`` for background.
"""

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from bishtorch.checks import (
    as_tensor,
    check_finite,
    check_floating,
    check_integer,
    check_range,
    check_same_device,
    check_shape,
)
from bishtorch.errors import InputError, InputTypeError


def check_clouds(name: str, clouds, labels: bool = True, min_points: int = 1) -> "list[SurfelCloud]":
    """``clouds`` (one :class:`SurfelCloud` or a non-empty sequence of them) as a list, each validated
    (:meth:`SurfelCloud.validate`, ``labels`` included or not) with at least ``min_points`` points, all on one
    device; an :mod:`bishtorch.errors` error naming ``name`` and the cloud otherwise."""
    one = isinstance(clouds, SurfelCloud)
    if not one and not isinstance(clouds, list | tuple):
        raise InputTypeError(f"{name}: expected a SurfelCloud or a list of them, got {type(clouds).__name__}")
    clouds = [clouds] if one else list(clouds)
    if not clouds:
        raise InputError(f"{name}: expected at least one cloud, got an empty list")
    for i, c in enumerate(clouds):
        if not isinstance(c, SurfelCloud):
            raise InputTypeError(f"{name}[{i}]: expected a SurfelCloud, got {type(c).__name__}")
        c.validate(labels)
        if len(c) < min_points:
            raise InputError(f"{name}[{i}] ({c.name}): expected at least {min_points} points, got {len(c)}")
    check_same_device({f"{name}[{i}]": c.points for i, c in enumerate(clouds)})
    return clouds


@dataclass
class LabeledMesh:
    """A triangle mesh with one part label per face.

    Attributes:
        name: unique object name, e.g. ``"Cup_21"`` or ``"jug_0003"``.
        category: category name, e.g. ``"Cup"``.
        vertices: ``[V, 3]`` float64 vertex positions (any unit until scaled).
        faces: ``[F, 3]`` int64 vertex indices (0-based).
        face_labels: ``[F]`` int64 label ids, indices into ``label_names``.
        label_names: the category's label names; id ``k`` is ``label_names[k]``.
        source: where the mesh came from (file path or generator description).
    """

    name: str
    category: str
    vertices: np.ndarray
    faces: np.ndarray
    face_labels: np.ndarray
    label_names: tuple[str, ...]
    source: str = ""


@dataclass
class SurfelCloud:
    """A labelled surfel cloud: points with normals, disk radii and part labels.

    Attributes:
        name, category: as in :class:`LabeledMesh`.
        points: ``[N, 3]`` float32, metres.
        normals: ``[N, 3]`` float32 unit normals (sign arbitrary).
        radii: ``[N]`` float32 surfel disk radii, metres.
        labels: ``[N]`` int64 part label ids (``-1`` = unknown).
        label_names: the category's label names.
    """

    name: str
    category: str
    points: Tensor
    normals: Tensor
    radii: Tensor
    labels: Tensor
    label_names: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self):
        """Checks once at the door: shapes, dtypes, one device, finite values, labels in ``[-1, L)``. Numpy arrays
        and lists are converted (float32 / int64); anything wrong is an :mod:`bishtorch.errors` error naming the
        field, the expected and the found."""
        what = f"SurfelCloud {self.name!r}"
        for n in ("points", "normals", "radii", "labels"):
            dtype = torch.int64 if n == "labels" else torch.float32
            setattr(self, n, as_tensor(f"{what}.{n}", getattr(self, n), dtype))
        self.label_names = tuple(self.label_names)
        self.validate()

    def validate(self, labels: bool = True) -> None:
        """The checks of construction again (a field may have been replaced since); ``labels=False`` leaves the
        labels out (a test cloud's labels are not needed to predict them)."""
        what = f"SurfelCloud {self.name!r}"
        fields = ("points", "normals", "radii", "labels") if labels else ("points", "normals", "radii")
        for n in fields:
            if not isinstance(getattr(self, n), Tensor):
                raise InputTypeError(f"{what}.{n}: expected a torch.Tensor, got {type(getattr(self, n)).__name__}")
        dims: dict = {}
        for n in fields:
            check_shape(f"{what}.{n}", getattr(self, n), ("N", 3) if n in ("points", "normals") else ("N",), dims)
        for n in ("points", "normals", "radii"):
            check_floating(f"{what}.{n}", getattr(self, n))
            check_finite(f"{what}.{n}", getattr(self, n))
        check_same_device({n: getattr(self, n) for n in fields})
        check_range(f"{what}.radii", self.radii, low=0.0)
        if labels:
            check_integer(f"{what}.labels", self.labels)
            high = len(self.label_names) - 1 if self.label_names else None
            check_range(f"{what}.labels", self.labels, low=-1, high=high)

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def to(self, device=None, dtype=None) -> "SurfelCloud":
        f = dict(device=device, dtype=dtype) if dtype is not None else dict(device=device)
        return SurfelCloud(
            self.name, self.category, self.points.to(**f), self.normals.to(**f), self.radii.to(**f),
            self.labels.to(device=device), self.label_names,
        )


class CloudBatch(NamedTuple):
    """Padded batch of surfel clouds.

    Attributes:
        points: ``[B, N, 3]`` float, zero padded.
        normals: ``[B, N, 3]`` float, zero padded.
        radii: ``[B, N]`` float, zero padded.
        labels: ``[B, N]`` int64, ``-1`` padded.
        lengths: ``[B]`` int64 number of valid points of each cloud.
    """

    points: Tensor
    normals: Tensor
    radii: Tensor
    labels: Tensor
    lengths: Tensor

    @staticmethod
    def from_clouds(clouds: "list[SurfelCloud]", labels: bool = True) -> "CloudBatch":
        """Pad and stack ``clouds`` (validated: :func:`check_clouds`); ``labels=False``: their labels are neither
        checked nor copied (all ``-1``)."""
        clouds = check_clouds("CloudBatch.from_clouds: clouds", clouds, labels=labels)
        B, N = len(clouds), max(len(c) for c in clouds)
        ref = clouds[0].points
        pts = ref.new_zeros(B, N, 3)
        nrm = ref.new_zeros(B, N, 3)
        rad = ref.new_zeros(B, N)
        lab = torch.full((B, N), -1, dtype=torch.long, device=ref.device)
        for i, c in enumerate(clouds):
            n = len(c)
            pts[i, :n], nrm[i, :n], rad[i, :n] = c.points, c.normals, c.radii
            if labels:
                lab[i, :n] = c.labels
        lengths = torch.tensor([len(c) for c in clouds], dtype=torch.long, device=ref.device)
        return CloudBatch(pts, nrm, rad, lab, lengths)


class Slabs(NamedTuple):
    """Slabs of a batch of images in one direction, padded to ``K`` slabs (see bish_spec.md section 5).

    Attributes:
        n: ``[*]`` int64 number of valid slabs (can be 0).
        start: ``[*, K]`` int64 first row of each slab (inclusive), ``-1`` padding.
        end: ``[*, K]`` int64 last row of each slab (inclusive), ``-1`` padding.
        rep: ``[*, K]`` int64 representative row, ``-1`` padding.
        height: ``[*, K]`` int64 ``end - start + 1``, ``-1`` padding.
        line: ``[*, K, W]`` bool foreground of the representative row, border columns 0 and ``W-1``
            always False; all False for padding.

    For the vertical direction the analysed image is the transpose of the silhouette: ``start/end/rep``
    are columns of the original image and ``line[k, j]`` is pixel ``(j, rep)`` of the original.
    (The released code stores it flipped, ``line[k, j] = G[W-1-j, rep]``; readers of the golden files flip.)
    """

    n: Tensor
    start: Tensor
    end: Tensor
    rep: Tensor
    height: Tensor
    line: Tensor


def check_slabs(name: str, slabs, dims: dict | None = None) -> Slabs:
    """``slabs`` (:class:`Slabs`, or prepared slabs: their ``.slabs``) with consistent fields ``n [*]``, ``start /
    end / rep / height [*, K]`` int64 and ``line [*, K, W]`` bool (``W`` bound in ``dims`` when given, so that two
    slab sets can be required to share it); shape and dtype only (no value scan)."""
    slabs = getattr(slabs, "slabs", slabs)
    if not isinstance(slabs, Slabs):
        raise InputTypeError(f"{name}: expected Slabs (bishtorch.ops.slabs.cut_slabs), got {type(slabs).__name__}")
    dims = {} if dims is None else dims
    own = {k: v for k, v in dims.items() if k == "W"}
    for f in ("start", "end", "rep", "height"):
        check_shape(f"{name}.{f}", getattr(slabs, f), (*slabs.n.shape, "K"), own)
        check_integer(f"{name}.{f}", getattr(slabs, f))
    check_shape(f"{name}.line", slabs.line, (*slabs.n.shape, "K", "W"), own)
    if slabs.line.dtype != torch.bool:
        raise InputTypeError(f"{name}.line: expected a bool tensor, got dtype {slabs.line.dtype}")
    dims["W"] = own["W"]
    return slabs


def concat_slabs(parts: "list[Slabs]") -> Slabs:
    """Concatenate slabs of several image batches along the leading axis."""
    return Slabs(*(torch.cat(ts, 0) for ts in zip(*parts, strict=True)))
