"""Small box scenes and a low-resolution camera shared by the fusion / occupancy / cluster / filter tests."""

import numpy as np
import torch

from bishtorch.scene.tabletop import Scene, SceneCfg, SceneObject, box_mesh
from bishtorch.sensor.camera import CameraCfg, look_at
from bishtorch.structures import LabeledMesh

# 120 x 90 px, ~62 deg horizontal field of view: ~8 mm pixel footprint at 0.8 m.
CAM = CameraCfg(width=120, height=90, fx=100.0, fy=100.0, cx=60.0, cy=45.0, min_range=0.3, max_range=2.0)


def box_object(k: int, center_xy, size) -> SceneObject:
    """Box ``size = (sx, sy, sz)`` resting on ``z = 0`` at ``center_xy``; top faces label 1, sides label 0."""
    c = (center_xy[0], center_xy[1], size[2] / 2)
    v, f = box_mesh(c, size)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    labels = (n[:, 2] > 0.5 * np.linalg.norm(n, axis=1)).astype(np.int64)
    mesh = LabeledMesh(f"box{k}", "box", v, f, labels, ("side", "top"))
    return SceneObject(k, mesh, np.eye(4), float(np.hypot(size[0], size[1]) / 2), np.asarray(center_xy, float))


def box_scene(objects=((0.0, 0.0, 0.12, 0.08, 0.1),), table=(1.2, 1.2)) -> Scene:
    """Table top at ``z = 0`` (4 cm thick) with boxes ``(x, y, sx, sy, sz)``."""
    tv, tf = box_mesh((0.0, 0.0, -0.02), (table[0], table[1], 0.04))
    objs = [box_object(k, o[:2], o[2:]) for k, o in enumerate(objects, start=1)]
    return Scene(SceneCfg(table_center=(0.0, 0.0, 0.0), table_size=table), tv, tf, objs)


def ring_poses(n: int = 4, radius: float = 0.8, elevation_deg: float = 50.0, target=(0.0, 0.0, 0.05),
               az0_deg: float = 0.0, az1_deg: float | None = None) -> torch.Tensor:
    """``[n, 4, 4]`` look-at poses on a ring around ``target`` (azimuths ``az0 .. az1``, default a full turn)."""
    az1 = az0_deg + 360.0 * (n - 1) / n if az1_deg is None else az1_deg
    az = torch.deg2rad(torch.linspace(az0_deg, az1, n, dtype=torch.float64))
    el = torch.deg2rad(torch.tensor(elevation_deg, dtype=torch.float64))
    t = torch.tensor(target, dtype=torch.float64)
    eye = torch.stack([az.cos() * el.cos(), az.sin() * el.cos(), el.sin().expand(n)], 1) * radius + t
    return look_at(eye, t.expand_as(eye))


def closest_truth(scene: Scene, points: torch.Tensor):
    """Distance of ``points [N, 3]`` to the scene surface and the object id / part label of the closest face."""
    import open3d as o3d

    rc, geom_obj, face_off, face_lab = scene.raycasting()
    q = o3d.core.Tensor(points.float().numpy())
    ans = rc.compute_closest_points(q)
    d = np.linalg.norm(ans["points"].numpy() - points.numpy(), axis=1)
    g = ans["geometry_ids"].numpy().astype(np.int64)
    prim = ans["primitive_ids"].numpy().astype(np.int64)
    return torch.from_numpy(d), torch.from_numpy(geom_obj[g]), torch.from_numpy(face_lab[face_off[g] + prim])
