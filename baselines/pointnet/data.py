"""PointNet inputs over the shared data layer, on the same :class:`~bishtorch.data.dataset.Fold` as BiSH-PA.

- :class:`PartSpace`: our datasets have per-category part label ids; PointNet's segmentation head outputs the
  union of all (category, part) pairs (*global* part ids, as ShapeNet-Part's 50 parts), category by category
  in sorted order.
- :class:`ObjectCloudSource` / :class:`ArrayCloudSource`: indexable clouds (an ``ObjectDataset`` or arrays
  such as the ModelNet40 HDF5 release), normalised to the unit sphere as the TF data (centroid at the origin,
  farthest point at distance 1).
- :class:`PointNetDataset`: a torch ``Dataset`` over a source and an index array; each item is a cloud
  resampled to a fixed number of points (seeded by ``(seed, epoch, index)``, so runs and resumed runs see the
  same data), its category id and its global part labels. Training items are augmented as the TF
  classification code (random rotation about the up axis, jitter N(0, 0.01) clipped to ±0.05). **Our clouds
  are z-up, so the rotation is about z** (TF rotates about y, ModelNet40's up axis; pass ``up_axis=1`` for
  y-up data).
"""

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
from torch.utils.data import Dataset

__all__ = [
    "PartSpace",
    "CloudSource",
    "ObjectCloudSource",
    "ArrayCloudSource",
    "PointNetDataset",
    "normalize_unit_sphere",
    "resample_indices",
    "rotate_up",
]


@dataclass(frozen=True)
class PartSpace:
    """Categories and the global part ids of their parts.

    Attributes:
        categories: sorted category names, ``[C]``.
        part_names: per category, its part names (local label ``k`` = ``part_names[c][k]``).
    """

    categories: tuple[str, ...]
    part_names: tuple[tuple[str, ...], ...]

    @classmethod
    def from_dataset(cls, dataset) -> "PartSpace":
        """From an ``ObjectDataset`` (``.categories``, ``.label_names(cat)``)."""
        cats = tuple(dataset.categories)
        return cls(cats, tuple(tuple(dataset.label_names(c)) for c in cats))

    @property
    def num_categories(self) -> int:
        return len(self.categories)

    @property
    def offsets(self) -> np.ndarray:
        """``[C + 1]`` first global id of each category (last entry = number of parts)."""
        return np.concatenate([[0], np.cumsum([len(p) for p in self.part_names])]).astype(np.int64)

    @property
    def num_parts(self) -> int:
        return int(self.offsets[-1])

    def category_parts(self, cat: int) -> list[int]:
        """Global part ids of category ``cat``."""
        o = self.offsets
        return list(range(int(o[cat]), int(o[cat + 1])))

    def to_global(self, cat: int, local: np.ndarray) -> np.ndarray:
        """Local labels ``[N]`` of a cloud of category ``cat`` -> global ids (negative stays -1)."""
        local = np.asarray(local, np.int64)
        return np.where(local >= 0, local + self.offsets[cat], -1)

    def to_local(self, cat: int, glob: np.ndarray) -> np.ndarray:
        """Global ids ``[N]`` -> local labels of category ``cat`` (ids outside the category -> -1)."""
        glob = np.asarray(glob, np.int64)
        lo, hi = self.offsets[cat], self.offsets[cat + 1]
        return np.where((glob >= lo) & (glob < hi), glob - lo, -1)

    def mask(self, device=None) -> torch.Tensor:
        """``[C, P]`` bool, True where part ``p`` belongs to category ``c``."""
        m = torch.zeros(self.num_categories, self.num_parts, dtype=torch.bool, device=device)
        for c in range(self.num_categories):
            m[c, self.offsets[c] : self.offsets[c + 1]] = True
        return m


class CloudSource(Protocol):
    """Indexable labelled clouds (what :class:`PointNetDataset` reads)."""

    name: str
    space: PartSpace

    def __len__(self) -> int: ...

    def category_ids(self) -> np.ndarray:
        """``[O]`` int64 category id of every cloud."""
        ...

    def get(self, i: int) -> tuple[np.ndarray, int, np.ndarray]:
        """Cloud ``i`` normalised to the unit sphere: points ``[N, 3]`` float32, category, global labels
        ``[N]``."""
        ...


def normalize_unit_sphere(points: np.ndarray) -> np.ndarray:
    """TF ``pc_normalize``: centroid at the origin, farthest point at distance 1. ``[N, 3]`` -> ``[N, 3]``."""
    p = np.asarray(points, np.float64)
    p = p - p.mean(0)
    r = np.sqrt((p * p).sum(1)).max()
    return (p / max(r, 1e-12)).astype(np.float32)


class ObjectCloudSource:
    """Clouds of a :class:`~bishtorch.data.dataset.ObjectDataset` (surfel points and part labels).

    Args:
        dataset: the objects.
        space: global part ids (default: from ``dataset``).
        name: recorded in results.
    """

    def __init__(self, dataset, space: PartSpace | None = None, name: str = "objects"):
        self.dataset = dataset
        self.space = space or PartSpace.from_dataset(dataset)
        self.name = name
        self._cat = np.array([self.space.categories.index(c) for c in dataset.object_categories], np.int64)
        self._cache: dict[int, tuple[np.ndarray, int, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.dataset)

    def category_ids(self) -> np.ndarray:
        return self._cat

    def get(self, i: int) -> tuple[np.ndarray, int, np.ndarray]:
        i = int(i)
        if i not in self._cache:
            cloud = self.dataset.cloud(i)
            cat = int(self._cat[i])
            pts = normalize_unit_sphere(cloud.points.numpy())
            self._cache[i] = (pts, cat, self.space.to_global(cat, cloud.labels.numpy()))
        return self._cache[i]


class ArrayCloudSource:
    """Clouds held in arrays (e.g. the ModelNet40 HDF5 release: no part labels).

    Args:
        points: ``[O, N, 3]`` float.
        categories: ``[O]`` int category ids.
        category_names: ``[C]`` names.
        labels: ``[O, N]`` global part labels, or ``None`` (all -1).
        name: recorded in results.
    """

    def __init__(
        self,
        points: np.ndarray,
        categories: np.ndarray,
        category_names,
        labels=None,
        name: str = "arrays",
        part_names=None,
    ):
        self.points = np.asarray(points, np.float32)
        self.cats = np.asarray(categories, np.int64).ravel()
        self.labels = None if labels is None else np.asarray(labels, np.int64)
        names = tuple(category_names)
        self.space = PartSpace(
            names, tuple(part_names) if part_names is not None else tuple(() for _ in names)
        )
        self.name = name

    def __len__(self) -> int:
        return len(self.cats)

    def category_ids(self) -> np.ndarray:
        return self.cats

    def get(self, i: int) -> tuple[np.ndarray, int, np.ndarray]:
        pts = normalize_unit_sphere(self.points[i])
        lab = np.full(len(pts), -1, np.int64) if self.labels is None else self.labels[i]
        return pts, int(self.cats[i]), lab


def resample_indices(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """``k`` point indices out of ``n``: without replacement when ``n >= k``, else all points plus random
    repeats."""
    if n >= k:
        return rng.choice(n, k, replace=False)
    return np.concatenate([rng.permutation(n), rng.choice(n, k - n, replace=True)])


def rotate_up(points: np.ndarray, angle: float, up_axis: int = 2) -> np.ndarray:
    """Rotate ``[N, 3]`` points by ``angle`` radians about the up axis (row vectors, as TF
    ``provider.py``)."""
    c, s = np.cos(angle), np.sin(angle)
    a, b = [ax for ax in range(3) if ax != up_axis]
    r = np.eye(3)
    r[a, a], r[a, b], r[b, a], r[b, b] = c, s, -s, c
    return (points @ r.astype(points.dtype)).astype(np.float32)


class PointNetDataset(Dataset):
    """Fixed-size PointNet samples of ``source`` clouds ``indices``.

    Args:
        source: a :class:`CloudSource`.
        indices: ``[O']`` indices into ``source`` (e.g. ``fold.train``).
        num_points: points per sample.
        seed: base seed of resampling and augmentation.
        augment: rotate about the up axis and jitter (training only).
        jitter_sigma, jitter_clip: TF 0.01 and 0.05 (unit-sphere units).
        up_axis: 2 for our z-up clouds.

    Items (dict): ``points [num_points, 3]`` float32, ``category`` int64, ``labels [num_points]`` int64
    global part
    ids (-1 unknown), ``index`` int64 (into ``source``).
    """

    def __init__(
        self,
        source: CloudSource,
        indices,
        num_points: int = 2048,
        seed: int = 0,
        augment: bool = False,
        jitter_sigma: float = 0.01,
        jitter_clip: float = 0.05,
        up_axis: int = 2,
    ):
        self.source = source
        self.indices = np.asarray(indices, np.int64)
        self.num_points = int(num_points)
        self.seed = int(seed)
        self.augment = augment
        self.jitter_sigma, self.jitter_clip = jitter_sigma, jitter_clip
        self.up_axis = up_axis
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Training: new resampling / augmentation each epoch (evaluation sets keep epoch 0)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, j: int) -> dict:
        i = int(self.indices[j])
        pts, cat, lab = self.source.get(i)
        rng = np.random.default_rng([self.seed, self.epoch, i])
        sel = resample_indices(len(pts), self.num_points, rng)
        p, lab = pts[sel], lab[sel]
        if self.augment:
            p = rotate_up(p, rng.uniform(0.0, 2.0 * np.pi), self.up_axis)
            if self.jitter_sigma > 0:
                p = p + np.clip(
                    self.jitter_sigma * rng.standard_normal(p.shape), -self.jitter_clip, self.jitter_clip
                ).astype(np.float32)
        return {
            "points": torch.from_numpy(np.ascontiguousarray(p, np.float32)),
            "category": torch.tensor(cat, dtype=torch.long),
            "labels": torch.from_numpy(np.ascontiguousarray(lab, np.int64)),
            "index": torch.tensor(i, dtype=torch.long),
        }
