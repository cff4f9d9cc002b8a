"""Mesh -> labelled surfel cloud, in the paper's way (one surfel per vertex) or by area-weighted sampling.

PSB units are arbitrary, so every mesh is first scaled to a physical size: its bounding-box half diagonal
becomes ``SurfelCfg.half_diagonal_m`` metres (default 0.15 m, i.e. a 30 cm diagonal: a household object).
Procedural objects are already in metres and keep their size with ``half_diagonal_m=None``.
"""

import hashlib
import json
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
import torch
from scipy.spatial import cKDTree

from bishtorch.errors import InputError
from bishtorch.structures import LabeledMesh, SurfelCloud


@dataclass(frozen=True)
class SurfelCfg:
    """How a mesh becomes a surfel cloud.

    Attributes:
        method: ``"vertices"`` (paper section IV: each vertex a surfel with its vertex normal and radius
            ``radius_m``; label = majority of its faces) or ``"sample"`` (area-weighted surface sampling).
        num_points: points drawn by ``"sample"``.
        seed: sampling seed (``"sample"`` only); the cloud is a pure function of mesh, settings and seed.
        half_diagonal_m: scale the mesh so that half its bounding-box diagonal is this many metres
            (``None`` keeps the mesh units, for meshes already in metres).
        radius_m: surfel radius of ``"vertices"`` (the paper's 1 cm).
        radius_rule: ``"fixed"`` (``radius_m`` for every surfel) or ``"knn"`` (the released code's rule,
            bish_spec.md section 3.1: max(``point_radius_m``, half the largest tangential 5-NN distance)).
        point_radius_m: the floor of the ``"knn"`` rule (released code: 5 mm).
    """

    method: Literal["vertices", "sample"] = "vertices"
    num_points: int = 3000
    seed: int = 0
    half_diagonal_m: float | None = 0.15
    radius_m: float = 0.01
    radius_rule: Literal["fixed", "knn"] = "fixed"
    point_radius_m: float = 0.005

    def key(self) -> str:
        """Stable digest of the settings (for cache keys)."""
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]


def scale_mesh(vertices: np.ndarray, half_diagonal_m: float | None) -> np.ndarray:
    """Scale ``[V, 3]`` vertices about their bounding-box centre so the half diagonal is ``half_diagonal_m``."""
    if half_diagonal_m is None:
        return vertices.astype(np.float64)
    lo, hi = vertices.min(0), vertices.max(0)
    half = 0.5 * float(np.linalg.norm(hi - lo))
    if half <= 0:
        raise ValueError("cannot scale a mesh whose vertices all coincide")
    centre = 0.5 * (lo + hi)
    return centre + (vertices - centre) * (half_diagonal_m / half)


def vertex_labels_by_majority(faces: np.ndarray, face_labels: np.ndarray, n_vertices: int,
                              n_labels: int) -> np.ndarray:
    """Label of each vertex = the most frequent label of its incident faces (ties: smallest id; -1 if none).

    Args:
        faces: ``[F, 3]`` vertex indices.
        face_labels: ``[F]`` label ids in ``0..n_labels-1``.

    Returns:
        ``[V]`` int64.
    """
    counts = np.zeros((n_vertices, n_labels), dtype=np.int64)
    np.add.at(counts, (faces.reshape(-1), np.repeat(face_labels, 3)), 1)
    out = counts.argmax(1)
    out[counts.sum(1) == 0] = -1
    return out


def estimate_normals(points: np.ndarray, k: int = 10) -> np.ndarray:
    """PCA normals over the ``k`` nearest neighbours (sign arbitrary), as PCL ``NormalEstimation``.

    Args:
        points: ``[N, 3]``.

    Returns:
        ``[N, 3]`` unit normals.
    """
    k = min(k, len(points))
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx.reshape(len(points), k)]                      # [N, k, 3]
    nb = nb - nb.mean(1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)                                  # ascending eigenvalues
    return vecs[:, :, 0]


def estimate_surfel_radii(points: np.ndarray, normals: np.ndarray, k: int = 5,
                          point_radius: float = 0.005) -> np.ndarray:
    """Surfel radii by the released code's rule (bish_spec.md section 3.1).

    ``m`` starts at ``2 * point_radius``; each of the ``k`` nearest neighbours ``j`` (self included and skipped)
    that lies roughly in the tangent plane (``|n_i . d| < 0.5``, ``d`` the unit direction) and farther than
    ``m`` raises ``m`` to its distance; the radius is ``m / 2``.

    Args:
        points, normals: ``[N, 3]``.

    Returns:
        ``[N]`` radii.
    """
    k = min(k, len(points))
    dist, idx = cKDTree(points).query(points, k=k)
    dist, idx = dist.reshape(len(points), k), idx.reshape(len(points), k)
    d = points[:, None, :] - points[idx]                          # [N, k, 3] from j to i
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = d / dist[..., None]
        tangential = (np.abs(np.einsum("nki,ni->nk", unit, normals)) < 0.5) & (dist > 0)
    m = np.maximum(2 * point_radius, np.where(tangential, dist, 0.0).max(1))
    return m / 2


def mesh_to_surfels(mesh: LabeledMesh, cfg: SurfelCfg = SurfelCfg()) -> SurfelCloud:
    """Turn a labelled mesh into a labelled surfel cloud.

    Args:
        mesh: the mesh; must have at least one face and finite coordinates.
        cfg: settings.

    Returns:
        float32 points (metres), unit normals, radii; int64 labels.
    """
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError(f"{mesh.source or mesh.name}: empty mesh")
    if not np.isfinite(mesh.vertices).all():
        raise ValueError(f"{mesh.source or mesh.name}: non-finite vertex coordinates")
    vertices = scale_mesh(mesh.vertices, cfg.half_diagonal_m)
    import trimesh  # only where meshes are sampled (the core imports without it)

    tm = trimesh.Trimesh(vertices, mesh.faces, process=False)
    if not tm.area > 0:
        raise InputError(f"{mesh.source or mesh.name}: every face has zero area (a degenerate mesh has no surface)")
    n_labels = len(mesh.label_names)
    if cfg.method == "vertices":
        used = np.unique(mesh.faces)                              # unreferenced vertices carry no label
        points = vertices[used]
        normals = np.asarray(tm.vertex_normals)[used]
        labels = vertex_labels_by_majority(mesh.faces, mesh.face_labels, len(vertices), n_labels)[used]
    elif cfg.method == "sample":
        if cfg.num_points <= 0:
            raise ValueError(f"SurfelCfg.num_points must be positive, got {cfg.num_points}")
        points, face_idx = trimesh.sample.sample_surface(tm, cfg.num_points, seed=cfg.seed)
        normals = np.asarray(tm.face_normals)[face_idx]
        labels = mesh.face_labels[face_idx]
    else:
        raise ValueError(f"SurfelCfg.method must be 'vertices' or 'sample', got {cfg.method!r}")
    if cfg.radius_rule == "fixed":
        radii = np.full(len(points), cfg.radius_m)
    elif cfg.radius_rule == "knn":
        radii = estimate_surfel_radii(points, normals, point_radius=cfg.point_radius_m)
    else:
        raise ValueError(f"SurfelCfg.radius_rule must be 'fixed' or 'knn', got {cfg.radius_rule!r}")
    normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    f32 = dict(dtype=torch.float32)
    return SurfelCloud(mesh.name, mesh.category, torch.as_tensor(points, **f32), torch.as_tensor(normals, **f32),
                       torch.as_tensor(radii, **f32), torch.as_tensor(labels, dtype=torch.long), mesh.label_names)
