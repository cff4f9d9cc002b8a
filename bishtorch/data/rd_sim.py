"""Loading the simulated RD-like dataset (built by :func:`bishtorch.task.rd_build.build_rd_dataset`): its labelled
clouds per completeness level as an :class:`~bishtorch.data.dataset.ObjectDataset`, its scan poses and fused scene
maps, and the labelled PLY / scene-map file formats.

Layout of a dataset folder (every file written atomically)::

    manifest.json           settings, provenance, scan poses, per object and level: file, map, points, purity, ...
    p025/<name>.ply ...     one folder per level (p025, p050, p075, p100), one binary PLY per object
    maps/p025/scene_000.npz the fused map of scene 0 at that level: ``points [N, 3]``, ``radii [N]`` (float32)

PLY vertex properties: ``x y z nx ny nz`` (float32, robot frame, metres), ``radius`` (float32), ``label``
(int32, ``-1`` unknown), ``red green blue`` (uchar, colour of the label, for viewers). Open3D reads the
positions, normals and colours; :func:`read_labelled_ply` reads everything back.
"""

import io
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from bishtorch.data.dataset import ObjectDataset, stratified_folds
from bishtorch.data.procedural import make_object
from bishtorch.errors import FileFormatError, InputError
from bishtorch.io.ply import PlyFormatError, check_ply_body, read_ply_header
from bishtorch.provenance import read_json, write_bytes
from bishtorch.structures import LabeledMesh, SurfelCloud

__all__ = ["RD_SIM_NAME", "RD_SIM_FORMAT", "RDSimDataset", "SceneMap", "level_dir", "write_labelled_ply",
           "read_labelled_ply", "write_scene_map", "read_scene_map", "load_rd_clouds", "summary"]


RD_SIM_NAME = "simulated RD-like"


RD_SIM_FORMAT = 2          # 2: fused scene maps per scene and level (format 1 had none)


_COLORS = np.array([[200, 200, 200], [228, 26, 28], [55, 126, 184], [77, 175, 74], [152, 78, 163],
                    [255, 127, 0], [166, 86, 40]], np.uint8)   # label -1, 0, 1, ...


def level_dir(fraction: float) -> str:
    """Folder name of a completeness level: ``0.25 -> "p025"``, ``1.0 -> "p100"``."""
    return f"p{round(100 * fraction):03d}"


_PLY_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
                       ("radius", "<f4"), ("label", "<i4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])


_PLY_TYPES = {"<f4": "float", "<i4": "int", "|u1": "uchar"}


def write_labelled_ply(path: str | Path, cloud: SurfelCloud, comments: tuple[str, ...] = ()) -> Path:
    """Write a labelled surfel cloud as a binary little-endian PLY (module docstring), atomically."""
    n = len(cloud)
    rec = np.zeros(n, _PLY_DTYPE)
    p, nrm = cloud.points.detach().cpu().numpy(), cloud.normals.detach().cpu().numpy()
    for a, name in enumerate("xyz"):
        rec[name], rec["n" + name] = p[:, a], nrm[:, a]
    rec["radius"] = cloud.radii.detach().cpu().numpy()
    lab = cloud.labels.detach().cpu().numpy().astype(np.int64)
    rec["label"] = lab
    rgb = _COLORS[np.clip(lab + 1, 0, len(_COLORS) - 1)]
    rec["red"], rec["green"], rec["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    head = ["ply", "format binary_little_endian 1.0"]
    head += [f"comment {c}" for c in (f"category {cloud.category}", f"labels {' '.join(cloud.label_names)}",
                                       *comments)]
    head += [f"element vertex {n}"]
    head += [f"property {_PLY_TYPES[rec.dtype[k].str]} {k}" for k in rec.dtype.names]
    head += ["end_header"]
    return write_bytes(path, ("\n".join(head) + "\n").encode() + rec.tobytes())


def read_labelled_ply(path: str | Path, name: str | None = None) -> SurfelCloud:
    """Read a PLY written by :func:`write_labelled_ply` (category and label names from its comments)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    data = path.read_bytes()
    head = read_ply_header(data, path)
    want = [(_PLY_TYPES[_PLY_DTYPE[k].str], k) for k in _PLY_DTYPE.names]
    if head.format != "binary_little_endian" or [(e.name, e.properties) for e in head.elements] != [("vertex", want)]:
        raise PlyFormatError(f"{path}: expected a binary little-endian PLY of one vertex element with properties "
                             f"{want}, got {head.format} {[(e.name, e.properties) for e in head.elements]}")
    check_ply_body(data, head, path)
    comments = dict(c.partition(" ")[::2] for c in head.comments)
    rec = np.frombuffer(data, _PLY_DTYPE, count=head.elements[0].count, offset=head.offset)
    pts = np.stack([rec["x"], rec["y"], rec["z"]], 1)
    nrm = np.stack([rec["nx"], rec["ny"], rec["nz"]], 1)
    try:
        return SurfelCloud(name or path.stem, comments.get("category", ""), torch.from_numpy(pts.copy()),
                           torch.from_numpy(nrm.copy()), torch.from_numpy(rec["radius"].copy()),
                           torch.from_numpy(rec["label"].astype(np.int64)), tuple(comments.get("labels", "").split()))
    except InputError as e:                                     # non-finite values, labels out of the table, ...
        raise PlyFormatError(f"{path}: {e}") from None


class SceneMap(NamedTuple):
    """A stored fused scene map: the occluders of the viewpoint filter's condition 4 (``viewpoint_filter``
    reads ``points`` and ``radii``)."""

    points: torch.Tensor     # [N, 3] float32, robot frame [m]
    radii: torch.Tensor      # [N] float32 [m]


def write_scene_map(path: str | Path, surfels) -> Path:
    """Write a fused map's points and radii as a compressed ``.npz``, atomically."""
    buf = io.BytesIO()
    np.savez_compressed(buf, points=surfels.points.detach().cpu().numpy().astype(np.float32),
                        radii=surfels.radii.detach().cpu().numpy().astype(np.float32))
    return write_bytes(path, buf.getvalue())


def read_scene_map(path: str | Path) -> SceneMap:
    """Read a map written by :func:`write_scene_map`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            if not {"points", "radii"} <= set(z.files):
                raise FileFormatError(f"{path}: a scene map needs 'points' and 'radii', has {sorted(z.files)}")
            pts, rad = z["points"], z["radii"]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        if isinstance(e, FileFormatError):
            raise
        raise FileFormatError(f"{path}: not a readable scene map ({e})") from None
    if pts.ndim != 2 or pts.shape[1] != 3 or rad.shape != (pts.shape[0],):
        raise FileFormatError(f"{path}: points {pts.shape} and radii {rad.shape} do not fit ([N, 3] and [N])")
    if not (np.isfinite(pts).all() and np.isfinite(rad).all()):
        raise FileFormatError(f"{path}: the map's points or radii are NaN or infinite")
    return SceneMap(torch.from_numpy(pts.copy()), torch.from_numpy(rad.copy()))


def _manifest(root: Path) -> dict:
    man = read_json(root / "manifest.json")
    if man.get("name") != RD_SIM_NAME or man.get("format") != RD_SIM_FORMAT:
        raise ValueError(f"{root}: not a {RD_SIM_NAME} dataset of format {RD_SIM_FORMAT}")
    return man


def load_rd_clouds(root: str | Path, fraction: float = 1.0, categories=None) -> list[SurfelCloud]:
    """The labelled clouds of one completeness level, sorted by (category, name); objects missing there are skipped."""
    return RDSimDataset(root, fraction, categories).clouds()


class RDSimDataset(ObjectDataset):
    """A built simulated RD-like dataset at one completeness level, with :class:`ObjectDataset`'s interface
    (``names``, ``object_categories``, ``categories``, ``label_names``, ``cloud``, ``clouds``, ``folds``), so
    :func:`bishtorch.eval.protocol.run_cross_validation` runs on it.

    Args:
        root: the folder written by :func:`build_rd_dataset`.
        fraction: completeness level (one of the manifest's).
        categories: categories to keep (``None`` = all).

    ``meshes`` are the procedural source objects (canonical frame), regenerated on first access; the clouds
    are in the robot frame, as scanned. :meth:`scan_poses` and :meth:`scene_map` give what the viewpoint-aware
    filter needs for a cloud; :meth:`at_level` opens the same dataset at another completeness level.
    """

    def __init__(self, root: str | Path, fraction: float = 1.0, categories=None):
        self.root = Path(root)
        self.manifest = _manifest(self.root)
        self.fraction = fraction
        key = level_dir(fraction)
        if key not in self.manifest["scan"]["levels"]:
            raise ValueError(f"{self.root}: no level {fraction} (has {sorted(self.manifest['scan']['levels'])})")
        objs = [o for o in self.manifest["objects"] if categories is None or o["category"] in categories]
        self.missing = [o["name"] for o in objs if o["levels"][key]["missing"]]
        self.records = [o for o in objs if not o["levels"][key]["missing"]]
        if not self.records:
            raise ValueError(f"{self.root}: no object at level {fraction}")
        self.orientation = "as_distributed"
        self.categories_kept = categories
        self._clouds: dict[int, SurfelCloud] = {}
        self._meshes: list[LabeledMesh] | None = None
        self._maps: dict[str, SceneMap] = {}

    def __len__(self) -> int:
        return len(self.records)

    @property
    def meshes(self) -> list[LabeledMesh]:
        if self._meshes is None:
            scale = float(self.manifest["cfg"].get("scale", 1.0))
            self._meshes = [_source_mesh(o, scale) for o in self.records]
        return self._meshes

    @property
    def names(self) -> list[str]:
        return [o["name"] for o in self.records]

    @property
    def object_categories(self) -> list[str]:
        return [o["category"] for o in self.records]

    def label_names(self, category: str) -> tuple[str, ...]:
        return tuple(next(o["label_names"] for o in self.records if o["category"] == category))

    def cloud(self, i: int) -> SurfelCloud:
        if i not in self._clouds:
            o = self.records[i]
            c = read_labelled_ply(self.root / o["levels"][level_dir(self.fraction)]["file"], o["name"])
            if c.category != o["category"] or list(c.label_names) != o["label_names"]:
                raise ValueError(f"{o['name']}: PLY and manifest disagree on category / labels")
            self._clouds[i] = c
        return self._clouds[i]

    def folds(self, k: int = 4, seed: int = 0):
        return stratified_folds(self.object_categories, k, seed)

    def at_level(self, fraction: float) -> "RDSimDataset":
        """The same dataset (same categories) at completeness level ``fraction``; objects missing there are
        absent (their names in ``missing``)."""
        if fraction == self.fraction:
            return self
        return RDSimDataset(self.root, fraction, self.categories_kept)

    def scan_poses(self) -> torch.Tensor:
        """``[F, 4, 4]`` float64 camera poses (``world <- camera_optical``) of this level's frames: the first ``F``
        poses of the scan path (every object of this level was fused from these frames)."""
        n = int(self.manifest["scan"]["levels"][level_dir(self.fraction)])
        return torch.tensor(self.manifest["scan"]["camera_poses"][:n], dtype=torch.float64)

    def scene_map(self, i: int) -> SceneMap:
        """The fused map of object ``i``'s scene at this level (cached; objects of one scene share it)."""
        o = self.records[i]
        file = o["levels"][level_dir(self.fraction)].get("map")
        if file is None:
            raise ValueError(f"{self.root}: {o['name']} has no scene map at level {self.fraction}")
        if file not in self._maps:
            self._maps[file] = read_scene_map(self.root / file)
        return self._maps[file]


def _source_mesh(o: dict, scale: float = 1.0) -> LabeledMesh:
    """Regenerate an object's procedural mesh (canonical frame, ``scale`` applied) from its manifest record."""
    _, category, seed = o["source"].split(":")
    m = make_object(category, int(seed.split("=")[1]), o["name"])
    m.vertices = m.vertices * scale
    return m


def summary(root: str | Path) -> str:
    """One line per level: objects present / missing and mean points (for logs)."""
    man = _manifest(Path(root))
    lines = []
    for key, frames in man["scan"]["levels"].items():
        ok = [o["levels"][key] for o in man["objects"] if not o["levels"][key]["missing"]]
        mean = sum(e["points"] for e in ok) / max(1, len(ok))
        lines.append(f"{key} ({frames} frames): {len(ok)}/{len(man['objects'])} objects, {mean:.0f} points on average")
    return "\n".join(lines)
