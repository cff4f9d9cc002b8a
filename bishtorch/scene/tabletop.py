"""Tabletop scenes: a table box in the robot frame with part-labelled objects placed on it.

Ids (also used by :mod:`bishtorch.scene.depth`): object id ``0`` is the table, ``k >= 1`` is
``scene.objects[k - 1]``; the part label of a table face is ``-1``.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from bishtorch.structures import LabeledMesh

TABLE_ID = 0


@dataclass(frozen=True)
class SceneCfg:
    """Table and placement settings (metres, robot base frame, ``z`` up).

    Attributes:
        table_center: centre of the table's top surface.
        table_size: ``(x, y)`` extent of the top.
        table_thickness: box thickness below the top.
        placement_size: ``(x, y)`` region, centred on the table, that holds every object's bounding circle.
        min_gap: minimum gap between two objects' bounding circles.
        max_tries: rejection-sampling attempts per object before the placement restarts.
        max_restarts: full restarts (all objects re-placed) before giving up.
    """

    table_center: tuple[float, float, float] = (0.95, 0.0, 0.0)
    table_size: tuple[float, float] = (0.8, 1.0)
    table_thickness: float = 0.04
    placement_size: tuple[float, float] = (0.45, 0.55)
    min_gap: float = 0.03
    max_tries: int = 200
    max_restarts: int = 50


@dataclass
class SceneObject:
    """One placed object.

    Attributes:
        object_id: ``k >= 1``.
        mesh: the object's mesh moved into the robot frame (face labels unchanged).
        pose: ``[4, 4]`` float64, robot frame <- object canonical frame (yaw about ``z`` + translation).
        radius: bounding-circle radius in the table plane [m].
        center: ``[2]`` bounding-circle centre in the robot frame [m].
    """

    object_id: int
    mesh: LabeledMesh
    pose: np.ndarray
    radius: float
    center: np.ndarray

    @property
    def category(self) -> str:
        return self.mesh.category


@dataclass
class Scene:
    """A table with objects, plus the lazily built Open3D ray-casting scene.

    Attributes:
        cfg: the settings.
        table_vertices: ``[8, 3]`` float64, table box corners.
        table_faces: ``[12, 3]`` int64.
        objects: placed objects, ``objects[k - 1].object_id == k``.
        seed: the placement seed.
    """

    cfg: SceneCfg
    table_vertices: np.ndarray
    table_faces: np.ndarray
    objects: list[SceneObject]
    seed: int = 0
    _rc: object = field(default=None, repr=False)

    def raycasting(self):
        """``(RaycastingScene, geometry_object_id [G] int64, face_offset [G] int64, face_labels [sum F] int64)``.

        Geometry ``g`` hits map to object id ``geometry_object_id[g]`` and part label
        ``face_labels[face_offset[g] + primitive_id]``. Built once and cached.
        """
        if self._rc is None:
            import open3d as o3d

            rc = o3d.t.geometry.RaycastingScene()
            meshes = [(TABLE_ID, self.table_vertices, self.table_faces, np.full(len(self.table_faces), -1))]
            meshes += [(o.object_id, o.mesh.vertices, o.mesh.faces, o.mesh.face_labels) for o in self.objects]
            ids, offsets, labels, off = [], [], [], 0
            for oid, v, f, lab in meshes:
                g = rc.add_triangles(o3d.core.Tensor(np.asarray(v, np.float32)),
                                     o3d.core.Tensor(np.asarray(f, np.uint32)))
                if g != len(ids):
                    raise RuntimeError("unexpected Open3D geometry id order")
                ids.append(oid)
                offsets.append(off)
                labels.append(np.asarray(lab, np.int64))
                off += len(f)
            self._rc = (rc, np.array(ids, np.int64), np.array(offsets, np.int64), np.concatenate(labels))
        return self._rc


def box_mesh(center, size) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box -> ``(vertices [8, 3], faces [12, 3])``, outward-oriented."""
    c, h = np.asarray(center, np.float64), 0.5 * np.asarray(size, np.float64)
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int64)
    return c + s * h, faces


def make_scene(objects: list[LabeledMesh], seed: int, cfg: SceneCfg = SceneCfg()) -> Scene:
    """Place objects on the table without overlap.

    Each object (canonical frame: resting on ``z = 0``) gets a random yaw and a uniformly sampled position
    such that its bounding circle lies inside the placement region and is at least ``min_gap`` from the
    circles already placed (rejection sampling in the given order, restarting from scratch when an object
    finds no place).

    Args:
        objects: meshes in metres, ``z`` up, resting on ``z = 0``.
        seed: placement seed (same seed and objects -> same scene).
        cfg: settings.

    Returns:
        The scene.

    Raises:
        ValueError: the objects do not fit after ``max_restarts`` restarts.
    """
    rng = np.random.default_rng(seed)
    cx, cy, top = cfg.table_center
    tv, tf = box_mesh((cx, cy, top - cfg.table_thickness / 2), (*cfg.table_size, cfg.table_thickness))
    half = 0.5 * np.asarray(cfg.placement_size)
    circles = []  # (canonical xy centre, radius) per object
    for obj in objects:
        v = np.asarray(obj.vertices, np.float64)
        c = 0.5 * (v[:, :2].min(0) + v[:, :2].max(0))
        r = float(np.linalg.norm(v[:, :2] - c, axis=1).max())
        if np.any(r > half):
            raise ValueError(f"{obj.name}: bounding circle r={r:.3f} m does not fit the placement region")
        circles.append((c, r))
    for _ in range(cfg.max_restarts):
        centres: list[np.ndarray] = []
        for _c, r in circles:
            for _ in range(cfg.max_tries):
                xy = np.array([cx, cy]) + rng.uniform(-(half - r), half - r)
                if all(np.linalg.norm(xy - p) >= r + rp + cfg.min_gap
                       for p, (_, rp) in zip(centres, circles, strict=False)):
                    centres.append(xy)
                    break
            else:
                break
        if len(centres) == len(objects):
            break
    else:
        raise ValueError(f"no free place found for all {len(objects)} objects "
                         f"({cfg.max_restarts} restarts x {cfg.max_tries} tries)")
    placed: list[SceneObject] = []
    for k, (obj, (c, r), xy) in enumerate(zip(objects, circles, centres, strict=True), start=1):
        yaw = rng.uniform(-math.pi, math.pi)
        cs, sn = math.cos(yaw), math.sin(yaw)
        T = np.eye(4)
        T[:3, :3] = [[cs, -sn, 0.0], [sn, cs, 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = [xy[0], xy[1], top]
        T[:2, 3] -= T[:2, :2] @ c  # rotate about the bounding-circle centre
        v = np.asarray(obj.vertices, np.float64)
        moved = LabeledMesh(name=obj.name, category=obj.category, vertices=v @ T[:3, :3].T + T[:3, 3],
                            faces=obj.faces, face_labels=obj.face_labels, label_names=obj.label_names,
                            source=obj.source)
        placed.append(SceneObject(object_id=k, mesh=moved, pose=T, radius=r, center=xy))
    return Scene(cfg=cfg, table_vertices=tv, table_faces=tf, objects=placed, seed=seed)
