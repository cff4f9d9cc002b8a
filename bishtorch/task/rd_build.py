"""Simulated RD-like dataset: procedural objects scanned on the table, fused and cut out as labelled clouds.

The paper's real-scan dataset ("RD": 34 household objects of 4 categories, 10 jug, 7 hammer, 8 fourleg,
9 cup, scanned by the eye-in-hand Astra-S and labelled by hand) is not available. This module builds a
**simulated RD-like** stand-in with the same composition: procedural objects
(:func:`bishtorch.data.procedural.make_dataset` with :data:`~bishtorch.data.procedural.RD_PROPORTIONS`, already
in metres at household sizes; ``scale`` multiplies them), each placed alone (or ``objects_per_scene = 2``
together) on the table with a seeded random pose, scanned along the full default scan path
(``configs/scan/default.yaml``) with the Astra-S-like camera (``configs/camera/astra_s.yaml``) and the depth
noise, TSDF-fused and clustered (:mod:`bishtorch.task.flow`). A pair that does not fit on the table
together is scanned as two single-object scenes (same placement seed); the manifest's ``scene_objects`` lists
what each scan held, so a scene is re-made by ``make_scene(objects, scene_seed, cfg.scene)``. An object's cloud
is the union of the clusters whose majority ground-truth id is that object; its per-point labels are the part
labels the fusion carried from the ray-cast frames (``keep="labelled"`` drops the cluster points fused with
another id or with no label, ``keep="cluster"`` keeps them with label ``-1``).

Partial scans (paper Fig. 10): for each ``fraction`` in ``fractions`` the first
``ceil(fraction * P)`` frames (:func:`~bishtorch.scene.scan_path.partial_path`) of the one simulated full scan
are fused (:meth:`~bishtorch.sensor.frames.Scan.prefix`: every level shares the full scan's frames, noise
included), so the same objects exist at every completeness level. An object with no cluster at some level is
recorded as missing there.

What the viewpoint-aware filter needs at evaluation time is stored too: the scan poses of every level (the first
``frames`` rows of the manifest's ``scan.camera_poses``, :meth:`~bishtorch.data.rd_sim.RDSimDataset.scan_poses`)
and, per scene and level, the fused scene map (points and radii, the occluders of the filter's condition 4,
:meth:`~bishtorch.data.rd_sim.RDSimDataset.scene_map`).

The files and their formats: :mod:`bishtorch.data.rd_sim` (which also loads the dataset).
"""

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from tqdm.auto import tqdm

from bishtorch.data.procedural import CATEGORIES, RD_PROPORTIONS, make_dataset
from bishtorch.data.rd_sim import RD_SIM_FORMAT, RD_SIM_NAME, level_dir, write_labelled_ply, write_scene_map
from bishtorch.paths import REPO_ROOT
from bishtorch.perception.clusters import segment_tabletop
from bishtorch.perception.stages import fuse_scan
from bishtorch.pipeline.segmenter import MIN_POINTS
from bishtorch.provenance import metadata, read_json, write_json
from bishtorch.scene.scan import simulate_scan
from bishtorch.scene.scan_path import ScanPath, ScanPathCfg, load_scan_cfg, make_scan_path, partial_path
from bishtorch.scene.tabletop import Scene, SceneCfg, make_scene
from bishtorch.sensor.camera import load_camera_cfg
from bishtorch.sensor.frames import SceneError, SurfelMap
from bishtorch.structures import LabeledMesh, SurfelCloud
from bishtorch.task.flow import ScenePipelineCfg

__all__ = ["RDSimCfg", "default_rd_cfg", "rd_objects", "object_cloud", "build_rd_dataset"]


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
    keep: Literal["labelled", "cluster"] = "labelled"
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


# --- building ------------------------------------------------------------------------------------------------------
def object_cloud(surfels: SurfelMap, cluster_of: torch.Tensor, clusters, object_id: int, mesh: LabeledMesh,
                 keep: Literal["labelled", "cluster"] = "labelled") -> tuple[SurfelCloud | None, dict]:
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




