"""Simulated RD-like dataset: procedural objects scanned on the table, fused and cut out as labelled clouds.

The paper's real-scan dataset ("RD": 34 household objects of 4 categories, 10 jug, 7 hammer, 8 fourleg,
9 cup, scanned by the eye-in-hand Astra-S and labelled by hand) is not available. This module builds a
**simulated RD-like** stand-in with the same composition: procedural objects
(:func:`bishtorch.data.procedural.make_dataset` with :data:`~bishtorch.data.procedural.RD_PROPORTIONS`, already
in metres at household sizes; ``scale`` multiplies them), each placed alone (or ``objects_per_scene = 2``
together) on the table with a seeded random pose, scanned along the full default scan path
(``configs/scan/default.yaml``) with the Astra-S-like camera (``configs/camera/astra_s.yaml``) and the depth
noise, TSDF-fused and clustered (:mod:`bishtorch.scene.pipeline`). A pair that does not fit on the table
together is scanned as two single-object scenes (same placement seed); the manifest's ``scene_objects`` lists
what each scan held, so a scene is re-made by ``make_scene(objects, scene_seed, cfg.scene)``. An object's cloud
is the union of the clusters whose majority ground-truth id is that object; its per-point labels are the part
labels the fusion carried from the ray-cast frames (``keep="labelled"`` drops the cluster points fused with
another id or with no label, ``keep="cluster"`` keeps them with label ``-1``).

Partial scans (paper Fig. 10): for each ``fraction`` in ``fractions`` the first
``ceil(fraction * P)`` frames (:func:`~bishtorch.scene.scan_path.partial_path`) of the one simulated full scan
are fused (:meth:`~bishtorch.scene.pipeline.Scan.prefix`: every level shares the full scan's frames, noise
included), so the same objects exist at every completeness level. An object with no cluster at some level is
recorded as missing there.

What the viewpoint-aware filter needs at evaluation time is stored too: the scan poses of every level (the
first ``frames`` rows of the manifest's ``scan.camera_poses``, :meth:`RDSimDataset.scan_poses`) and, per scene and
level, the fused scene map (points and radii, the occluders of the filter's condition 4,
:meth:`RDSimDataset.scene_map`).

Layout of a dataset folder (every file written atomically)::

    manifest.json           settings, provenance, scan poses, per object and level: file, map, points, purity, ...
    p025/<name>.ply ...     one folder per level (p025, p050, p075, p100), one binary PLY per object
    maps/p025/scene_000.npz the fused map of scene 0 at that level: ``points [N, 3]``, ``radii [N]`` (float32)

PLY vertex properties: ``x y z nx ny nz`` (float32, robot frame, metres), ``radius`` (float32), ``label``
(int32, ``-1`` unknown), ``red green blue`` (uchar, colour of the label, for viewers). Open3D reads the
positions, normals and colours; :func:`read_labelled_ply` reads everything back.
"""

import io
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from tqdm.auto import tqdm

from bishtorch.data.dataset import ObjectDataset, stratified_folds
from bishtorch.data.procedural import CATEGORIES, RD_PROPORTIONS, make_dataset, make_object
from bishtorch.paths import REPO_ROOT
from bishtorch.pipeline.segmenter import MIN_POINTS
from bishtorch.provenance import metadata, read_json, write_bytes, write_json
from bishtorch.scene.camera import load_camera_cfg
from bishtorch.scene.clusters import segment_tabletop
from bishtorch.scene.fusion import SurfelMap
from bishtorch.scene.pipeline import SceneError, ScenePipelineCfg, fuse_scan, simulate_scan
from bishtorch.scene.scan_path import ScanPath, ScanPathCfg, load_scan_cfg, make_scan_path, partial_path
from bishtorch.scene.tabletop import Scene, SceneCfg, make_scene
from bishtorch.structures import LabeledMesh, SurfelCloud

__all__ = ["RD_SIM_NAME", "RDSimCfg", "RDSimDataset", "SceneMap", "default_rd_cfg", "rd_objects",
           "build_rd_dataset", "object_cloud", "write_labelled_ply", "read_labelled_ply", "write_scene_map",
           "read_scene_map", "load_rd_clouds", "level_dir", "summary"]

RD_SIM_NAME = "simulated RD-like"
RD_SIM_FORMAT = 2          # 2: fused scene maps per scene and level (format 1 had none)
_COLORS = np.array([[200, 200, 200], [228, 26, 28], [55, 126, 184], [77, 175, 74], [152, 78, 163],
                    [255, 127, 0], [166, 86, 40]], np.uint8)   # label -1, 0, 1, ...


@dataclass(frozen=True)
class RDSimCfg:
    """Settings of the simulated RD-like dataset.

    Attributes:
        counts: ``(category, objects)`` pairs (default: the paper's RD, 34 objects).
        seed: object shapes (:func:`~bishtorch.data.procedural.make_dataset` seed), scene placement and noise.
        objects_per_scene: 1 (each object alone) or 2 (objects paired in a seeded random order).
        fractions: scan completeness levels written (each in ``(0, 1]``).
        scale: size factor applied to the procedural objects (they are already household-sized, in metres).
        keep: ``"labelled"`` (only points fused with the object's id and a part label) or ``"cluster"``.
        pipeline: camera, noise, fusion and clustering (its ``view_filter`` is not used here).
        scan: the scan path.
        scene: table and placement.
    """

    counts: tuple[tuple[str, int], ...] = tuple(RD_PROPORTIONS.items())
    seed: int = 0
    objects_per_scene: int = 1
    fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
    scale: float = 1.0
    keep: str = "labelled"
    pipeline: ScenePipelineCfg = field(default_factory=ScenePipelineCfg)
    scan: ScanPathCfg = field(default_factory=ScanPathCfg)
    scene: SceneCfg = field(default_factory=SceneCfg)

    def __post_init__(self):
        if self.objects_per_scene not in (1, 2):
            raise ValueError(f"objects_per_scene must be 1 or 2, got {self.objects_per_scene}")
        if not self.fractions or any(not 0 < f <= 1 for f in self.fractions):
            raise ValueError(f"fractions must be in (0, 1], got {self.fractions}")
        if self.keep not in ("labelled", "cluster"):
            raise ValueError(f"keep must be 'labelled' or 'cluster', got {self.keep!r}")
        if self.scale <= 0:
            raise ValueError(f"scale must be positive, got {self.scale}")
        unknown = [c for c, _ in self.counts if c not in CATEGORIES]
        if unknown:
            raise ValueError(f"unknown categories {unknown}; expected some of {sorted(CATEGORIES)}")


def default_rd_cfg(**kw) -> RDSimCfg:
    """:class:`RDSimCfg` with the camera of ``configs/camera/astra_s.yaml`` and the path of
    ``configs/scan/default.yaml`` (keyword arguments override fields)."""
    cam = load_camera_cfg(REPO_ROOT / "configs" / "camera" / "astra_s.yaml")
    scan = load_scan_cfg(REPO_ROOT / "configs" / "scan" / "default.yaml")
    pipe = kw.pop("pipeline", ScenePipelineCfg())
    return RDSimCfg(pipeline=replace(pipe, camera=cam), scan=kw.pop("scan", scan), **kw)


def level_dir(fraction: float) -> str:
    """Folder name of a completeness level: ``0.25 -> "p025"``, ``1.0 -> "p100"``."""
    return f"p{round(100 * fraction):03d}"


def rd_objects(cfg: RDSimCfg) -> list[LabeledMesh]:
    """The procedural objects of the dataset (canonical frames, ``scale`` applied), names ``{category}_{i:04d}``."""
    counts = dict(cfg.counts)
    meshes = make_dataset(categories=list(counts), per_category=counts, seed=cfg.seed)
    if cfg.scale != 1.0:
        for m in meshes:
            m.vertices = m.vertices * cfg.scale
    return meshes


def _scene_groups(n: int, cfg: RDSimCfg) -> list[list[int]]:
    """Object indices of each scene: one each, or pairs in a seeded random order."""
    if cfg.objects_per_scene == 1:
        return [[i] for i in range(n)]
    order = np.random.default_rng([cfg.seed, 2]).permutation(n).tolist()
    return [sorted(order[i:i + 2]) for i in range(0, n, 2)]


def _scene_seed(cfg: RDSimCfg, k: int) -> int:
    return int(np.random.SeedSequence([cfg.seed, 7, k]).generate_state(1, np.uint32)[0])


# --- PLY -------------------------------------------------------------------------------------------------------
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
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise ValueError(f"{path}: not a PLY file")
    lines = data[:end].decode().splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise ValueError(f"{path}: expected a binary little-endian PLY")
    props = [ln.split()[-1] for ln in lines if ln.startswith("property ")]
    if props != list(_PLY_DTYPE.names):
        raise ValueError(f"{path}: vertex properties {props}, expected {list(_PLY_DTYPE.names)}")
    n = int(next(ln.split()[-1] for ln in lines if ln.startswith("element vertex")))
    comments = {ln.split()[1]: ln.split(maxsplit=2)[2] if len(ln.split()) > 2 else ""
                for ln in lines if ln.startswith("comment ")}
    rec = np.frombuffer(data, _PLY_DTYPE, count=n, offset=end + len(b"end_header\n"))
    pts = np.stack([rec["x"], rec["y"], rec["z"]], 1)
    nrm = np.stack([rec["nx"], rec["ny"], rec["nz"]], 1)
    return SurfelCloud(name or path.stem, comments.get("category", ""), torch.from_numpy(pts.copy()),
                       torch.from_numpy(nrm.copy()), torch.from_numpy(rec["radius"].copy()),
                       torch.from_numpy(rec["label"].astype(np.int64)), tuple(comments.get("labels", "").split()))


class SceneMap(NamedTuple):
    """A stored fused scene map: the occluders of the viewpoint filter's condition 4 (``viewpoint_filter``
    reads ``points`` and ``radii``)."""

    points: torch.Tensor     # [N, 3] float32, robot frame [m]
    radii: torch.Tensor      # [N] float32 [m]


def write_scene_map(path: str | Path, surfels: SurfelMap) -> Path:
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
    with np.load(path, allow_pickle=False) as z:
        if not {"points", "radii"} <= set(z.files):
            raise ValueError(f"{path}: a scene map needs 'points' and 'radii', has {sorted(z.files)}")
        pts, rad = z["points"], z["radii"]
    if pts.ndim != 2 or pts.shape[1] != 3 or rad.shape != (pts.shape[0],):
        raise ValueError(f"{path}: points {pts.shape} and radii {rad.shape} do not fit ([N, 3] and [N])")
    return SceneMap(torch.from_numpy(pts.copy()), torch.from_numpy(rad.copy()))


# --- building ------------------------------------------------------------------------------------------------------
def object_cloud(surfels: SurfelMap, cluster_of: torch.Tensor, clusters, object_id: int, mesh: LabeledMesh,
                 keep: str = "labelled") -> tuple[SurfelCloud | None, dict]:
    """The labelled cloud of scene object ``object_id``: the union of the clusters matched to it.

    Args:
        surfels: the fused map ``[N]``.
        cluster_of: ``[N]`` cluster index per map point (``Segmentation.cluster_of``).
        clusters: ``Segmentation.clusters``.
        object_id: the object's id in the scene.
        mesh: the object (name, category, label names).
        keep: ``"labelled"`` or ``"cluster"`` (module docstring).

    Returns:
        ``(cloud or None when no cluster matched, stats)``; the cloud's labels are the fused part labels.
    """
    mine = [i for i, c in enumerate(clusters) if c.object_id == object_id]
    rows = torch.nonzero(torch.isin(cluster_of, torch.tensor(mine, dtype=torch.long))).flatten()
    m = surfels.select(rows)
    own = (m.object_id == object_id) & (m.part_label >= 0)
    stats = {"clusters": len(mine), "cluster_points": len(m), "purity": float(own.double().mean()) if len(m) else 0.0}
    if keep == "labelled":
        m = m.select(own)
        labels = m.part_label
    else:
        labels = torch.where(own, m.part_label, -1)
    stats["points"] = len(m)
    stats["label_counts"] = torch.bincount(labels[labels >= 0], minlength=len(mesh.label_names)).tolist()
    if len(m) < MIN_POINTS:
        return None, stats
    cloud = SurfelCloud(mesh.name, mesh.category, m.points, m.normals, m.radii, labels.clone(),
                        tuple(mesh.label_names))
    return cloud, stats


def _scan_scene(scene: Scene, path: ScanPath, cfg: RDSimCfg, seed: int, levels: list[tuple[float, int]],
                out: Path, names: list[str], k: int = 0) -> dict:
    """Scan scene ``k`` once, fuse every level's prefix, write each object's cloud and the level's fused map;
    returns per-object records."""
    pc = cfg.pipeline
    scan = simulate_scan(scene, path, pc.camera, pc.noise, seed, pc.joint_speed, pc.dwell_s)
    rec: dict[str, dict] = {n: {} for n in names}
    for frac, n_frames in levels:
        key = level_dir(frac)
        try:
            surfels = fuse_scan(scan.prefix(n_frames), pc.camera, pc.fusion)
            seg = segment_tabletop(surfels, pc.clusters, scene)
        except (SceneError, ValueError) as e:
            for n in names:
                rec[n][key] = {"frames": n_frames, "missing": True, "reason": str(e)}
            continue
        map_file = Path("maps") / key / f"scene_{k:03d}.npz"
        write_scene_map(out / map_file, surfels)
        for obj, name in zip(scene.objects, names, strict=True):
            cloud, stats = object_cloud(surfels, seg.cluster_of, seg.clusters, obj.object_id, obj.mesh, cfg.keep)
            entry = {"frames": n_frames, "missing": cloud is None, "map": map_file.as_posix(),
                     "map_points": len(surfels), **stats}
            if cloud is None:
                entry["reason"] = f"no cluster with >= {MIN_POINTS} labelled points"
            else:
                file = Path(key) / f"{name}.ply"
                write_labelled_ply(out / file, cloud, (f"{RD_SIM_NAME} dataset", f"scan frames {n_frames}"))
                entry["file"] = file.as_posix()
            rec[name][key] = entry
    return rec


def _place(meshes: list[LabeledMesh], group: list[int], seed: int, cfg: SceneCfg) -> list[tuple[list[int], Scene]]:
    """The scene(s) of a group: all together, or each object alone when they do not fit on the table together."""
    try:
        return [(group, make_scene([meshes[i] for i in group], seed, cfg))]
    except ValueError:
        if len(group) == 1:
            raise
        return [([i], make_scene([meshes[i]], seed, cfg)) for i in group]


def _scan_group(scene: Scene, group: list[int], k: int, seed: int, meshes, path, cfg, levels, out, objects) -> None:
    """Scan placed scene ``k`` (objects ``group``, placement seed ``seed``) and append its objects' records."""
    names = [meshes[i].name for i in group]
    rec = _scan_scene(scene, path, cfg, seed, levels, out, names, k)
    for i, obj in zip(group, scene.objects, strict=True):
        m = meshes[i]
        objects.append({"name": m.name, "category": m.category, "label_names": list(m.label_names),
                        "source": m.source, "scene": k, "scene_objects": names, "scene_seed": seed,
                        "object_id": obj.object_id, "pose": obj.pose.tolist(), "levels": rec[m.name]})


def build_rd_dataset(out_dir: str | Path, cfg: RDSimCfg | None = None, path: ScanPath | None = None,
                     progress: bool = True) -> dict:
    """Build the simulated RD-like dataset into ``out_dir`` (module docstring); returns the manifest.

    Args:
        out_dir: output folder (created; existing files of the same names are replaced).
        cfg: settings (default :func:`default_rd_cfg`).
        path: a solved scan path (default: solved from ``cfg.scan`` by IK, ~0.5 min).
        progress: tqdm progress bar over the scenes.
    """
    cfg = default_rd_cfg() if cfg is None else cfg
    out = Path(out_dir)
    t0 = time.perf_counter()
    path = make_scan_path(cfg.scan) if path is None else path
    levels = [(f, len(partial_path(path, f))) for f in cfg.fractions]
    meshes = rd_objects(cfg)
    objects, n_scenes = [], 0
    for k, group in enumerate(tqdm(_scene_groups(len(meshes), cfg), desc=RD_SIM_NAME, unit="scene",
                                   disable=not progress)):
        seed = _scene_seed(cfg, k)
        for sub, scene in _place(meshes, group, seed, cfg.scene):
            _scan_group(scene, sub, n_scenes, seed, meshes, path, cfg, levels, out, objects)
            n_scenes += 1
    objects.sort(key=lambda o: (o["category"], o["name"]))
    from bishtorch.config.convert import to_dict

    manifest = {
        "name": RD_SIM_NAME, "format": RD_SIM_FORMAT,
        "note": "simulated stand-in for the paper's real-scan dataset RD (not available): procedural objects, "
                "simulated Astra-S-like scans, TSDF fusion, labels from the ray-cast ground truth",
        "meta": metadata(), "cfg": to_dict(cfg),
        "scan": {"poses": len(path), "camera_poses": path.camera_poses.double().tolist(), "q": path.q.tolist(),
                 "levels": {level_dir(f): n for f, n in levels}},
        "objects": objects, "seconds": time.perf_counter() - t0,
    }
    return read_json(write_json(out / "manifest.json", manifest))   # as stored (tuples become lists)


# --- loading -------------------------------------------------------------------------------------------------------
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
