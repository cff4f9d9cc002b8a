"""On-disk cache of derived data (surfel clouds), keyed by the source checksum and the settings.

Writes are atomic: a file is written under a temporary name in the same folder and renamed, so an interrupted
run never leaves a half-written entry; a corrupt entry is dropped and recomputed.
"""

import hashlib
import zipfile
from pathlib import Path

import numpy as np
import torch

from bishtorch import paths
from bishtorch.provenance import atomic_path
from bishtorch.structures import LabeledMesh, SurfelCloud


def mesh_digest(mesh: LabeledMesh) -> str:
    """sha256 of the mesh arrays and labels (what a surfel cloud is computed from)."""
    h = hashlib.sha256()
    for a in (mesh.vertices.astype(np.float64), mesh.faces.astype(np.int64), mesh.face_labels.astype(np.int64)):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update("\x00".join(mesh.label_names).encode())
    return h.hexdigest()


def atomic_save_npz(path: Path, **arrays) -> None:
    """Save arrays to ``path`` (.npz) atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)


class SurfelCache:
    """Cache of :class:`SurfelCloud` objects under ``<root>/surfels/``."""

    def __init__(self, root: str | Path | None = None):
        self.root = Path(root) if root is not None else paths.cache_dir()

    def path(self, mesh: LabeledMesh, cfg_key: str) -> Path:
        return self.root / "surfels" / f"{mesh.name}-{mesh_digest(mesh)[:16]}-{cfg_key}.npz"

    def get_or_compute(self, mesh: LabeledMesh, cfg) -> SurfelCloud:
        """Load the cached cloud of ``mesh`` under settings ``cfg`` (a SurfelCfg), computing it if needed."""
        from bishtorch.data.surfels import mesh_to_surfels

        path = self.path(mesh, cfg.key())
        if path.is_file():
            try:
                with np.load(path) as z:
                    return SurfelCloud(mesh.name, mesh.category, torch.from_numpy(z["points"]),
                                       torch.from_numpy(z["normals"]), torch.from_numpy(z["radii"]),
                                       torch.from_numpy(z["labels"]), mesh.label_names)
            except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
                path.unlink(missing_ok=True)                   # corrupt entry (zip CRC, arrays, values): recompute
        cloud = mesh_to_surfels(mesh, cfg)
        atomic_save_npz(path, points=cloud.points.numpy(), normals=cloud.normals.numpy(),
                        radii=cloud.radii.numpy(), labels=cloud.labels.numpy())
        return cloud
