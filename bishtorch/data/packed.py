"""Packed clouds: a dataset's points and part labels in one small file, for machines its meshes cannot reach.

The labelled PSB is 66 MB of meshes and the GPU machine takes at most 64 MiB with the working tree, while
PointNet reads only the points and labels of each cloud. :func:`pack_dataset` writes them (every point of every
cloud, in the dataset's order) to one ``.npz``: coordinates quantized to 16 bits over each cloud's bounding box
(error at most 1/131070 of the box per axis, under 2e-5 for a cloud in the unit sphere), labels as int16, the
names, categories, label names, the data settings they came from and a SHA-256 of the arrays. :class:`PackedDataset`
reads it back with :class:`~bishtorch.data.dataset.ObjectDataset`'s interface (same objects, order and folds).

Normals and radii are not stored: the clouds read back have zero normals and radii, enough for PointNet and
not for rendering (BiSH-PA needs the meshes' surfels).
"""

import hashlib
import io
import json
from pathlib import Path

import numpy as np
import torch

from bishtorch.data.dataset import ObjectDataset, stratified_folds
from bishtorch.errors import FileFormatError
from bishtorch.provenance import write_bytes
from bishtorch.structures import SurfelCloud

__all__ = ["FORMAT", "PackedDataset", "pack_dataset"]

FORMAT = 1
_ARRAYS = ("offsets", "lo", "step", "q", "labels")


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for k in _ARRAYS:
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def pack_dataset(dataset: ObjectDataset, path: str | Path, settings: dict | None = None) -> Path:
    """Write the points and labels of every cloud of ``dataset`` to ``path`` (``.npz``, atomically).

    Args:
        dataset: the objects (an :class:`ObjectDataset` or anything with its interface).
        path: the file to write.
        settings: the data settings the clouds came from (recorded; :meth:`PackedDataset.check` compares them).
    """
    clouds = dataset.clouds()
    pts = [c.points.double().numpy() for c in clouds]
    lo = np.stack([p.min(0) for p in pts])                                   # [O, 3]
    step = np.stack([(p.max(0) - p.min(0)) / 65535.0 for p in pts])          # [O, 3]
    step = np.where(step > 0, step, 1.0)
    q = np.concatenate([np.rint((p - lo[i]) / step[i]) for i, p in enumerate(pts)]).astype(np.uint16)
    arrays = {"offsets": np.cumsum([0] + [len(p) for p in pts]).astype(np.int64), "lo": lo, "step": step, "q": q,
              "labels": np.concatenate([c.labels.numpy() for c in clouds]).astype(np.int16)}
    meta = {"format": FORMAT, "names": dataset.names, "object_categories": dataset.object_categories,
            "label_names": {c: list(dataset.label_names(c)) for c in dataset.categories},
            "settings": settings or {}, "sha256": _digest(arrays)}
    buf = io.BytesIO()
    np.savez_compressed(buf, meta=np.array(json.dumps(meta)), **arrays)
    return write_bytes(path, buf.getvalue())


class PackedDataset:
    """The clouds of a :func:`pack_dataset` file, with :class:`ObjectDataset`'s interface (``names``,
    ``object_categories``, ``categories``, ``label_names``, ``cloud``, ``clouds``, ``folds``).

    Raises:
        FileFormatError: the file is missing, not a packed file, of another format, or its arrays do not match
            their checksum.
    """

    orientation = "as_distributed"

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            with np.load(self.path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: z[k] for k in _ARRAYS}
        except FileNotFoundError:
            raise FileFormatError(f"{self.path}: no such packed-clouds file") from None
        except (OSError, KeyError, ValueError, EOFError) as e:
            raise FileFormatError(f"{self.path}: not a packed-clouds file ({e})") from None
        if meta.get("format") != FORMAT:
            raise FileFormatError(f"{self.path}: format {meta.get('format')!r}, this version reads {FORMAT}")
        if meta.get("sha256") != _digest(arrays):
            raise FileFormatError(f"{self.path}: the arrays do not match their checksum (a damaged copy?)")
        self.meta, self._a = meta, arrays
        self._clouds: dict[int, SurfelCloud] = {}

    def check(self, settings: dict) -> None:
        """Raise :class:`FileFormatError` when the recorded data settings differ from ``settings`` (the
        fields both give)."""
        rec = self.meta["settings"]
        diff = sorted(k for k in set(rec) & set(settings) if rec[k] != settings[k])
        if diff:
            raise FileFormatError(f"{self.path}: packed from other data settings (differs in "
                                  + ", ".join(f"{k}: {rec[k]!r} here, {settings[k]!r} asked" for k in diff) + ")")

    def __len__(self) -> int:
        return len(self.meta["names"])

    @property
    def names(self) -> list[str]:
        return list(self.meta["names"])

    @property
    def object_categories(self) -> list[str]:
        return list(self.meta["object_categories"])

    @property
    def categories(self) -> list[str]:
        return sorted(set(self.object_categories))

    def label_names(self, category: str) -> tuple[str, ...]:
        return tuple(self.meta["label_names"][category])

    def cloud(self, i: int) -> SurfelCloud:
        """Cloud ``i``: the de-quantized points (float32), its labels, zero normals and radii."""
        if i not in self._clouds:
            a, s, e = self._a, int(self._a["offsets"][i]), int(self._a["offsets"][i + 1])
            pts = torch.from_numpy(a["lo"][i] + a["q"][s:e].astype(np.float64) * a["step"][i]).float()
            cat = self.object_categories[i]
            self._clouds[i] = SurfelCloud(self.names[i], cat, pts, torch.zeros_like(pts), torch.zeros(e - s),
                                          torch.from_numpy(a["labels"][s:e].astype(np.int64)), self.label_names(cat))
        return self._clouds[i]

    def clouds(self, indices=None, progress: bool = False) -> list[SurfelCloud]:
        return [self.cloud(int(i)) for i in (range(len(self)) if indices is None else indices)]

    def folds(self, k: int = 4, seed: int = 0):
        return stratified_folds(self.object_categories, k, seed)
