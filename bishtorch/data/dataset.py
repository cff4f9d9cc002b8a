"""Labelled object datasets and their folds, shared by BiSH-PA and the PointNet baselines.

One :class:`ObjectDataset` holds the meshes and (lazily, cached on disk) their surfel clouds; folds are
indices into it, so every method that trains or matches on a fold sees the very same objects.
"""

from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np
from sklearn.model_selection import StratifiedKFold, train_test_split
from tqdm.auto import tqdm

from bishtorch.data.cache import SurfelCache
from bishtorch.data.orient import canonical_frame
from bishtorch.data.surfels import SurfelCfg
from bishtorch.structures import LabeledMesh, SurfelCloud


@dataclass(frozen=True)
class DataCfg:
    """Which objects to load and how to turn them into clouds.

    Attributes:
        name: short name of this dataset choice, for run folders and reports (e.g. ``"psb15"``).
        source: ``"procedural"`` (generated, no download: the embedded default), ``"psb"``, or ``"rd_sim"`` (a
            simulated RD-like dataset built by :func:`bishtorch.task.rd_build.build_rd_dataset`; the
            surfel settings and ``orientation`` do not apply, its clouds are the scanned ones).
        categories: category names to keep (``None`` = all of the source).
        per_category: procedural objects per category.
        seed: procedural generation seed.
        psb_root: folder or ``.tar.xz`` of the labelled PSB (``None`` = ``$BISHTORCH_PSB`` or the shared copy).
        verify_checksums: check PSB files against the manifest.
        surfels: mesh -> cloud settings.
        cache_dir: surfel cache folder (``None`` = ``$BISHTORCH_CACHE`` or ``<repo>/.cache``).
        orientation: ``"as_distributed"`` (the paper) or ``"pca"`` (each cloud rotated into its principal
            axes, :mod:`bishtorch.data.orient`; uses the points only).
        rd_root: folder of the simulated RD-like dataset (``source="rd_sim"``).
        rd_fraction: its scan completeness level (0.25, 0.5, 0.75 or 1.0 as built).
        packed: a :func:`bishtorch.data.packed.pack_dataset` file to read these objects' points and labels from
            instead of the meshes (where the meshes cannot travel; normals and radii are not in it, so for
            PointNet only); it must have been packed from the same settings.
    """

    name: str = "procedural"
    source: Literal["procedural", "psb", "rd_sim"] = "procedural"
    categories: list[str] | None = None
    per_category: int = 5
    seed: int = 0
    psb_root: str | None = None
    verify_checksums: bool = True
    surfels: SurfelCfg = field(default_factory=lambda: SurfelCfg(method="sample", num_points=3000,
                                                                  half_diagonal_m=None, radius_rule="knn"))
    cache_dir: str | None = None
    orientation: Literal["as_distributed", "pca"] = "as_distributed"
    rd_root: str | None = None
    rd_fraction: float = 1.0
    packed: str | None = None

    def identity(self) -> dict:
        """The settings that decide which clouds this is (recorded in a packed file, compared on reading)."""
        keep = ("name", "source", "categories", "per_category", "seed", "surfels", "orientation", "rd_fraction")
        return {k: (asdict(v) if is_dataclass(v) else v)
                for k, v in ((k, getattr(self, k)) for k in keep)}


class Fold(NamedTuple):
    """Indices into an :class:`ObjectDataset`: ``train`` (labelled bank / training set) and ``test``."""

    train: np.ndarray
    test: np.ndarray


def stratified_folds(categories: list[str], k: int = 4, seed: int = 0) -> list[Fold]:
    """k-fold cross-validation stratified by category, shuffled with ``seed`` (deterministic).

    Args:
        categories: category of each object, ``[O]``.
        k: number of folds (each category needs at least ``k`` objects).
        seed: shuffling seed; Table III repeats with seeds ``0..9``.

    Returns:
        ``k`` folds whose test sets partition ``range(O)``.
    """
    cats = np.asarray(categories)
    names, counts = np.unique(cats, return_counts=True)
    if k < 2:
        raise ValueError(f"k-fold needs k >= 2, got {k}")
    if counts.min() < k:
        small = ", ".join(f"{n} ({c})" for n, c in zip(names, counts, strict=True) if c < k)
        raise ValueError(f"{k}-fold cross-validation needs >= {k} objects per category; too few: {small}")
    skf = StratifiedKFold(n_splits=k, shuffle=True, random_state=seed)
    return [Fold(np.sort(tr), np.sort(te)) for tr, te in skf.split(np.zeros(len(cats)), cats)]


def validation_split(train: np.ndarray, categories: list[str], fraction: float = 0.1,
                     seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Split training indices into (fit, validation), stratified when every category allows it."""
    cats = np.asarray(categories)[train]
    n_val = max(1, int(round(fraction * len(train))))
    stratify = cats if np.unique(cats).size <= n_val and np.unique(cats, return_counts=True)[1].min() >= 2 else None
    fit, val = train_test_split(train, test_size=n_val, random_state=seed, stratify=stratify)
    return np.sort(fit), np.sort(val)


def load_meshes(cfg: DataCfg, progress: bool = False) -> list[LabeledMesh]:
    """Load or generate the meshes named by ``cfg``, sorted by (category, name)."""
    if cfg.source == "procedural":
        from bishtorch.data import procedural

        meshes = procedural.make_dataset(categories=cfg.categories, per_category=cfg.per_category, seed=cfg.seed)
    elif cfg.source == "psb":
        from bishtorch.data.psb import PSBDataset

        meshes = PSBDataset(cfg.psb_root, verify=cfg.verify_checksums).load(cfg.categories, progress=progress)
    else:
        raise ValueError(f"load_meshes: data.source must be 'procedural' or 'psb', got {cfg.source!r} "
                         "(rd_sim datasets hold scanned clouds: use ObjectDataset.from_cfg)")
    return sorted(meshes, key=lambda m: (m.category, m.name))


class ObjectDataset:
    """Labelled objects of several categories, with surfel clouds computed on demand and cached.

    Args:
        meshes: the objects.
        surfels: mesh -> cloud settings.
        cache_dir: cache folder (``None`` = default).
        orientation: ``"as_distributed"`` or ``"pca"`` (see :class:`DataCfg`).
    """

    def __init__(self, meshes: list[LabeledMesh], surfels: SurfelCfg = SurfelCfg(),
                 cache_dir: str | Path | None = None, orientation: str = "as_distributed"):
        if orientation not in ("as_distributed", "pca"):
            raise ValueError(f"orientation must be 'as_distributed' or 'pca', got {orientation!r}")
        if not meshes:
            raise ValueError("ObjectDataset needs at least one mesh")
        self.meshes = list(meshes)
        self.surfel_cfg = surfels
        self.cache = SurfelCache(cache_dir)
        self.orientation = orientation
        self._clouds: dict[int, SurfelCloud] = {}

    @classmethod
    def from_cfg(cls, cfg: DataCfg, progress: bool = False) -> "ObjectDataset":
        if cfg.packed is not None:
            from bishtorch.data.packed import PackedDataset

            packed = PackedDataset(cfg.packed)
            packed.check(cfg.identity())
            return packed
        if cfg.source == "rd_sim":
            from bishtorch.data.rd_sim import RDSimDataset

            if cfg.rd_root is None:
                raise ValueError("data.source=rd_sim needs data.rd_root (a folder built by "
                                 "bishtorch.task.rd_build.build_rd_dataset)")
            return RDSimDataset(cfg.rd_root, cfg.rd_fraction, cfg.categories)
        return cls(load_meshes(cfg, progress), cfg.surfels, cfg.cache_dir, cfg.orientation)

    def __len__(self) -> int:
        return len(self.meshes)

    @property
    def names(self) -> list[str]:
        return [m.name for m in self.meshes]

    @property
    def object_categories(self) -> list[str]:
        """Category of each object, ``[O]``."""
        return [m.category for m in self.meshes]

    @property
    def categories(self) -> list[str]:
        """Sorted category names."""
        return sorted(set(self.object_categories))

    def label_names(self, category: str) -> tuple[str, ...]:
        return next(m.label_names for m in self.meshes if m.category == category)

    def cloud(self, i: int) -> SurfelCloud:
        """Surfel cloud of object ``i`` (computed once, cached on disk)."""
        if i not in self._clouds:
            cloud = self.cache.get_or_compute(self.meshes[i], self.surfel_cfg)
            self._clouds[i] = canonical_frame(cloud) if self.orientation == "pca" else cloud
        return self._clouds[i]

    def clouds(self, indices=None, progress: bool = False) -> list[SurfelCloud]:
        idx = range(len(self)) if indices is None else indices
        return [self.cloud(int(i)) for i in tqdm(idx, desc="surfels", unit="obj", disable=not progress)]

    def folds(self, k: int = 4, seed: int = 0) -> list[Fold]:
        """Stratified k-fold split of this dataset (see :func:`stratified_folds`)."""
        return stratified_folds(self.object_categories, k, seed)
