"""Loader of the labelled Princeton Segmentation Benchmark (Chen et al. 2009, labels of Kalogerakis et al. 2010).

The data are research-only: they are read from where they lie (a ``.tar.xz`` or an extracted folder, the path
from configuration, ``$BISHTORCH_PSB``, or ``<shared>/data/psb_labeled``) and never copied into the project.

Layout (see ``SOURCE.md`` next to the archive): ``LabeledDB_new/<Category>/<id>.off`` and ``<id>_labels.txt``,
plus ``manifest.tsv`` (id, category, counts, label names, sha256 of the ``.off``). Label names map to ids per
category: id = index in the sorted list of the category's label names over all its models (the golden vectors
use the same rule).
"""

import hashlib
import tarfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from bishtorch import paths
from bishtorch.io.mesh_files import MeshFormatError, parse_face_labels, parse_off
from bishtorch.structures import LabeledMesh

ARCHIVE_NAME = "LabeledDB_new.tar.xz"
FOLDER_NAME = "LabeledDB_new"


@dataclass(frozen=True)
class PSBEntry:
    """One manifest row."""

    id: int
    category: str
    n_vertices: int
    n_faces: int
    labels: dict  # label name -> number of faces
    sha256_off: str

    @property
    def name(self) -> str:
        return f"{self.category}_{self.id}"


def read_manifest(path: Path) -> list[PSBEntry]:
    """Read ``manifest.tsv``; raises :class:`MeshFormatError` naming the file, line and field on bad rows."""
    lines = Path(path).read_text().splitlines()
    if not lines or not lines[0].startswith("id\tcategory"):
        raise MeshFormatError(str(path), "missing header line 'id\\tcategory\\t...'")
    out = []
    for no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        f = line.split("\t")
        if len(f) != 7:
            raise MeshFormatError(str(path), f"line {no}: expected 7 tab-separated fields, got {len(f)}")
        try:
            labels = {k: int(v) for k, v in (kv.rsplit(":", 1) for kv in f[5].split(";") if kv)}
            out.append(PSBEntry(int(f[0]), f[1], int(f[2]), int(f[3]), labels, f[6]))
        except ValueError as e:
            raise MeshFormatError(str(path), f"line {no}: bad field ({e})") from None
    return out


class PSBDataset:
    """The labelled PSB, read from a ``.tar.xz`` or an extracted folder.

    Args:
        root: the folder holding ``LabeledDB_new.tar.xz`` and/or ``LabeledDB_new/`` and ``manifest.tsv``, the
            archive itself, or the extracted ``LabeledDB_new`` folder. Default: :func:`bishtorch.paths.psb_dir`.
        verify: check each ``.off`` against the manifest's sha256 and counts.

    Example:
        >>> ds = PSBDataset()                        # doctest: +SKIP
        >>> meshes = ds.load(categories=["Cup"])     # doctest: +SKIP
    """

    def __init__(self, root: str | Path | None = None, verify: bool = True):
        root = Path(root) if root is not None else paths.psb_dir()
        if not root.exists():
            raise FileNotFoundError(
                f"PSB data not found at {root}: set data.psb_root (or $BISHTORCH_PSB) to the folder or .tar.xz")
        self.archive: Path | None = None
        self.folder: Path | None = None
        if root.is_file():
            self.archive, base = root, root.parent
        elif (root / FOLDER_NAME).is_dir():
            self.folder, base = root / FOLDER_NAME, root
        elif (root / ARCHIVE_NAME).is_file():
            self.archive, base = root / ARCHIVE_NAME, root
        elif any(p.suffix == ".off" for p in root.glob("*/*.off")):
            self.folder, base = root, root.parent
        else:
            raise FileNotFoundError(f"{root}: neither {ARCHIVE_NAME} nor an extracted {FOLDER_NAME}/ folder")
        self.verify = verify
        manifest = next((p for p in (base / "manifest.tsv", root / "manifest.tsv") if p.is_file()), None)
        self.manifest_path = manifest
        self.entries = read_manifest(manifest) if manifest else None
        if self.entries is None and verify:
            raise FileNotFoundError(f"{base}/manifest.tsv not found: needed to verify checksums (verify=False skips)")
        self._by_name = {e.name: e for e in self.entries} if self.entries else {}

    # --- metadata -------------------------------------------------------------------------------------------
    @property
    def categories(self) -> list[str]:
        """Sorted category names."""
        if self.entries:
            return sorted({e.category for e in self.entries})
        return sorted(p.name for p in self.folder.iterdir() if p.is_dir()) if self.folder else []

    def label_names(self, category: str) -> tuple[str, ...]:
        """Sorted label names of a category (over all its models in the manifest)."""
        if not self.entries:
            raise RuntimeError("label_names needs the manifest")
        names = sorted({n for e in self.entries if e.category == category for n in e.labels})
        if not names:
            raise KeyError(f"category {category!r} not in the PSB manifest ({', '.join(self.categories)})")
        return tuple(names)

    # --- loading --------------------------------------------------------------------------------------------
    def load(self, categories: list[str] | None = None, ids: list[int] | None = None,
             progress: bool = False) -> list[LabeledMesh]:
        """Load models, sorted by (category, id).

        Args:
            categories: restrict to these categories (default all).
            ids: restrict to these PSB ids.
            progress: show a progress bar.

        Returns:
            one :class:`LabeledMesh` per model, face labels as per-category ids.
        """
        if categories is not None:
            unknown = sorted(set(categories) - set(self.categories))
            if unknown:
                raise KeyError(f"unknown PSB categories {unknown}; known: {', '.join(self.categories)}")
        want = None if categories is None else set(categories)
        wanted_ids = None if ids is None else set(int(i) for i in ids)
        raw: dict[tuple[str, int], dict[str, bytes]] = {}
        total = None
        if self.entries:
            total = sum(1 for e in self.entries if (want is None or e.category in want)
                        and (wanted_ids is None or e.id in wanted_ids))
        bar = tqdm(total=total, desc="PSB", unit="model", disable=not progress)
        for rel, data in self._iter_files(want):
            cat, fname = rel.split("/")[-2:]
            stem = fname[:-len("_labels.txt")] if fname.endswith("_labels.txt") else fname[:-len(".off")]
            try:
                mid = int(stem)
            except ValueError:
                continue
            if wanted_ids is not None and mid not in wanted_ids:
                continue
            slot = raw.setdefault((cat, mid), {})
            slot["labels" if fname.endswith("_labels.txt") else "off"] = data
            if len(slot) == 2:
                bar.update(1)
        bar.close()
        meshes = []
        for (cat, mid), files in sorted(raw.items()):
            base = f"{self.archive or self.folder}:{cat}/{mid}"
            if "off" not in files or "labels" not in files:
                missing = "labels file" if "labels" not in files else ".off mesh"
                raise MeshFormatError(base, f"missing {missing}")
            meshes.append(self._build(cat, mid, files["off"], files["labels"], base))
        if self.entries:
            expected = {(e.category, e.id) for e in self.entries if (want is None or e.category in want)
                        and (wanted_ids is None or e.id in wanted_ids)}
            missing = sorted(expected - set(raw))
            if missing:
                raise MeshFormatError(str(self.archive or self.folder),
                                      f"{len(missing)} models of the manifest are missing, e.g. {missing[:3]}")
        return meshes

    def _iter_files(self, want: set[str] | None):
        """Yield ``(relative path, bytes)`` of the ``.off`` / ``_labels.txt`` files of the wanted categories."""
        def keep(rel: str) -> bool:
            parts = rel.split("/")
            return (len(parts) >= 2 and (rel.endswith(".off") or rel.endswith("_labels.txt"))
                    and (want is None or parts[-2] in want))

        if self.folder is not None:
            for p in sorted(self.folder.glob("*/*")):
                rel = f"{p.parent.name}/{p.name}"
                if p.is_file() and keep(rel):
                    yield rel, p.read_bytes()
            return
        try:
            with tarfile.open(self.archive, "r:*") as tar:
                for member in tar:
                    if member.isfile() and keep(member.name):
                        f = tar.extractfile(member)
                        yield member.name, f.read()
        except (tarfile.TarError, EOFError, OSError) as e:
            raise MeshFormatError(str(self.archive), f"cannot read archive ({e})") from None

    def _build(self, cat: str, mid: int, off: bytes, labels: bytes, where: str) -> LabeledMesh:
        entry = self._by_name.get(f"{cat}_{mid}")
        if self.verify:
            if entry is None:
                raise MeshFormatError(f"{where}.off", "model not listed in the manifest")
            digest = hashlib.sha256(off).hexdigest()
            if digest != entry.sha256_off:
                raise MeshFormatError(f"{where}.off", f"wrong checksum: sha256 {digest[:12]}..., manifest says "
                                                      f"{entry.sha256_off[:12]}...")
        vertices, faces = parse_off(off, f"{where}.off")
        if entry is not None and (len(vertices), len(faces)) != (entry.n_vertices, entry.n_faces):
            raise MeshFormatError(f"{where}.off", f"counts {len(vertices)}/{len(faces)} differ from the manifest's "
                                                  f"{entry.n_vertices}/{entry.n_faces}")
        by_name = parse_face_labels(labels, len(faces), f"{where}_labels.txt")
        names = self.label_names(cat) if self.entries else tuple(sorted(by_name))
        face_labels = np.full(len(faces), -1, dtype=np.int64)
        for name, idx in by_name.items():
            if name not in names:
                raise MeshFormatError(f"{where}_labels.txt", f"label {name!r} not among {cat}'s labels {names}")
            face_labels[idx] = names.index(name)
        return LabeledMesh(f"{cat}_{mid}", cat, vertices, faces, face_labels, names,
                           source=f"{where}.off")
