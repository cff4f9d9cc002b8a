"""Tests of the PointNet baselines; :func:`toy_dataset` is a tiny in-memory stand-in for ``ObjectDataset``."""

import numpy as np
import torch

from bishtorch.structures import SurfelCloud


class ToyDataset:
    """Two categories of labelled clouds with the ``ObjectDataset`` interface the baselines read.

    ``"ball"``: points on a sphere, parts (``top``, ``bottom``) by the sign of z. ``"box"``: points on a
    flat box, parts (``left``, ``mid``, ``right``) by x.
    Each object is a fresh random sample (``seed``, index).
    """

    def __init__(self, per_category: int = 6, num_points: int = 300, seed: int = 0):
        self._clouds = []
        rng = np.random.default_rng(seed)
        for cat in ("ball", "box"):
            for i in range(per_category):
                if cat == "ball":
                    p = rng.standard_normal((num_points, 3))
                    p /= np.linalg.norm(p, axis=1, keepdims=True)
                    lab = (p[:, 2] < 0).astype(np.int64)
                    names = ("top", "bottom")
                else:
                    p = rng.uniform(-1, 1, (num_points, 3)) * np.array([1.0, 0.5, 0.1])
                    lab = np.digitize(p[:, 0], [-0.33, 0.33]).astype(np.int64)
                    names = ("left", "mid", "right")
                p = p * rng.uniform(0.5, 2.0) + rng.uniform(-1, 1, 3)
                t = torch.from_numpy(p.astype(np.float32))
                self._clouds.append(
                    SurfelCloud(
                        f"{cat}_{i}",
                        cat,
                        t,
                        torch.zeros_like(t),
                        torch.ones(len(t)),
                        torch.from_numpy(lab),
                        names,
                    )
                )

    def __len__(self) -> int:
        return len(self._clouds)

    @property
    def object_categories(self) -> list[str]:
        return [c.category for c in self._clouds]

    @property
    def categories(self) -> list[str]:
        return sorted(set(self.object_categories))

    def label_names(self, category: str) -> tuple[str, ...]:
        return next(c.label_names for c in self._clouds if c.category == category)

    def cloud(self, i: int) -> SurfelCloud:
        return self._clouds[i]

    def folds(self, k: int = 4, seed: int = 0):
        from bishtorch.data.dataset import stratified_folds  # lazy: sklearn is slow to import

        return stratified_folds(self.object_categories, k, seed)
