"""Tabletop segmentation of a fused map: RANSAC table plane, then Euclidean clusters of what lies above it.

1. Plane: Open3D ``segment_plane`` (RANSAC, inlier distance ``th_plane = 2 cm``, Table I), seeded. A plane
   whose normal is more than ``max_tilt_deg`` from ``up`` is rejected, its inliers removed and RANSAC run again
   (up to ``plane_tries`` times), so a large wall or box side cannot be taken for the table.
2. Objects: the points more than ``th_plane`` above the plane (the normal oriented along ``up``); points on or
   below it (table top, edges, legs) are dropped.
3. Euclidean clustering with ``th_cl = 2 cm`` as PCL's ``EuclideanClusterExtraction`` (which the paper's
   ROS / PCL pipeline presumably used): connected components of the graph linking points closer than
   ``th_cl`` (scipy ``cKDTree.query_pairs`` + ``connected_components``). This is single linkage, i.e. DBSCAN
   with ``min_points = 1``; chosen over Open3D's ``cluster_dbscan`` because it is exactly the PCL rule, has no
   density parameter to tune, and is deterministic. Clusters smaller than ``min_cluster_size`` (or larger than
   ``max_cluster_size``) are discarded; the rest are ordered by decreasing size.
4. Evaluation: each cluster gets the ground-truth object id most frequent among its points' fused ids
   (``-1`` ids ignored unless all are ``-1``) and the fraction of points with that id (purity).
"""

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from bishtorch.checks import check_at_least, check_positive
from bishtorch.sensor.frames import SurfelMap
from bishtorch.structures import SurfelCloud

__all__ = ["ClusterCfg", "Cluster", "Segmentation", "fit_table_plane", "euclidean_clusters", "segment_tabletop"]


@dataclass(frozen=True)
class ClusterCfg:
    """Plane removal and clustering settings (metres).

    Attributes:
        th_plane: RANSAC inlier distance and height above the plane below which points are dropped.
        ransac_n, ransac_iters: points per hypothesis, iterations.
        seed: Open3D RANSAC seed.
        up: world up direction (the table normal is expected along it).
        max_tilt_deg: largest accepted angle between the plane normal and ``up``.
        plane_tries: RANSAC runs before giving up on a horizontal plane.
        th_cl: Euclidean clustering distance.
        min_cluster_size, max_cluster_size: accepted cluster sizes (points); ``None`` = no upper bound.
    """

    th_plane: float = 0.02
    ransac_n: int = 3
    ransac_iters: int = 1000
    seed: int = 0
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    max_tilt_deg: float = 15.0
    plane_tries: int = 3
    th_cl: float = 0.02
    min_cluster_size: int = 50
    max_cluster_size: int | None = None

    def __post_init__(self):
        check_positive(self, "th_plane", "th_cl")
        check_at_least(self, 3, "ransac_n")
        check_at_least(self, 1, "ransac_iters", "plane_tries", "min_cluster_size")
        check_at_least(self, self.min_cluster_size, "max_cluster_size")


@dataclass
class Cluster:
    """One object cluster.

    Attributes:
        cloud: its points as a :class:`SurfelCloud`; labels = the fused ground-truth part labels of the points
            whose fused object id is ``object_id``, ``-1`` for the others.
        index: ``[n]`` int64 rows of the map.
        object_id: majority ground-truth object id (``-1`` unknown, ``0`` table).
        purity: fraction of the cluster's points carrying ``object_id``.
    """

    cloud: SurfelCloud
    index: Tensor
    object_id: int
    purity: float

    def __len__(self) -> int:
        return int(self.index.shape[0])


@dataclass
class Segmentation:
    """Result of :func:`segment_tabletop`.

    Attributes:
        plane: ``[4]`` float64 ``(a, b, c, d)``, ``a x + b y + c z + d = 0``, unit normal along ``up``.
        plane_inliers: ``[N]`` bool RANSAC inliers.
        above: ``[N]`` bool points kept for clustering.
        cluster_of: ``[N]`` int64 cluster index of each map point (``-1`` none).
        clusters: accepted clusters, largest first.
    """

    plane: Tensor
    plane_inliers: Tensor
    above: Tensor
    cluster_of: Tensor
    clusters: list[Cluster]


def fit_table_plane(points: Tensor, cfg: ClusterCfg = ClusterCfg()) -> tuple[Tensor, Tensor]:
    """RANSAC table plane.

    Args:
        points: ``[N, 3]`` world points.
        cfg: settings.

    Returns:
        ``(plane [4] float64 with the normal along up, inliers [N] bool)``.

    Raises:
        ValueError: fewer than ``ransac_n`` points, or no plane within ``max_tilt_deg`` of ``up``.
    """
    import open3d as o3d

    pts = points.detach().double().cpu().numpy()
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < cfg.ransac_n:
        raise ValueError(f"need [N, 3] points with N >= {cfg.ransac_n}, got {tuple(points.shape)}")
    up = np.asarray(cfg.up, np.float64)
    up /= np.linalg.norm(up)
    remaining = np.arange(len(pts))
    o3d.utility.random.seed(cfg.seed)
    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)   # Open3D's RANSAC draws from several threads: seeded, it is reproducible on one
    try:
        return _fit_plane(pts, remaining, up, points.device, cfg)
    finally:
        o3d.utility.set_max_threads(threads)


def _fit_plane(pts: np.ndarray, remaining: np.ndarray, up: np.ndarray, device, cfg: ClusterCfg):
    import open3d as o3d

    for _ in range(cfg.plane_tries):
        if len(remaining) < cfg.ransac_n:
            break
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts[remaining]))
        model, inl = pcd.segment_plane(cfg.th_plane, cfg.ransac_n, cfg.ransac_iters)
        model = np.asarray(model, np.float64)
        model /= np.linalg.norm(model[:3])
        if model[:3] @ up < 0:
            model = -model
        if model[:3] @ up >= math.cos(math.radians(cfg.max_tilt_deg)):
            inliers = np.zeros(len(pts), bool)
            inliers[remaining[np.asarray(inl, np.int64)]] = True
            return torch.from_numpy(model), torch.from_numpy(inliers).to(device)
        remaining = np.delete(remaining, np.asarray(inl, np.int64))
    raise ValueError(f"no plane within {cfg.max_tilt_deg} deg of up={cfg.up} after {cfg.plane_tries} tries")


def euclidean_clusters(points: Tensor, th_cl: float, min_size: int = 1, max_size: int | None = None) -> Tensor:
    """Connected components of the ``||p_i - p_j|| <= th_cl`` graph.

    Args:
        points: ``[N, 3]``.
        th_cl: linking distance.
        min_size, max_size: accepted component sizes.

    Returns:
        ``[N]`` int64 cluster index, ``-1`` for points of rejected components; clusters numbered by decreasing
        size (ties: by smallest point index).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pts = points.detach().double().cpu().numpy()
    n = len(pts)
    if n == 0:
        return torch.empty(0, dtype=torch.long, device=points.device)
    pairs = cKDTree(pts).query_pairs(th_cl, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs), bool), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    comp = torch.from_numpy(comp.astype(np.int64))
    sizes = torch.bincount(comp)
    first = torch.full_like(sizes, n).scatter_reduce(0, comp, torch.arange(n), "amin")
    ok = sizes >= min_size
    if max_size is not None:
        ok &= sizes <= max_size
    order = sorted(torch.nonzero(ok).flatten().tolist(), key=lambda c: (-int(sizes[c]), int(first[c])))
    remap = torch.full_like(sizes, -1)
    remap[torch.tensor(order, dtype=torch.long)] = torch.arange(len(order))
    return remap[comp].to(points.device)


def _majority(ids: Tensor) -> tuple[int, float]:
    """Most frequent id (``-1`` ignored unless alone; ties: the smallest id) and its fraction of ``ids``."""
    known = ids[ids >= 0]
    pool = known if len(known) else ids
    vals, counts = torch.unique(pool, return_counts=True)
    best = int(vals[int(counts.argmax())])
    return best, float((ids == best).double().mean())


def segment_tabletop(surfels: SurfelMap, cfg: ClusterCfg = ClusterCfg(), scene=None) -> Segmentation:
    """Remove the table plane and cluster the objects of a fused map.

    Args:
        surfels: the fused map.
        cfg: settings.
        scene: optional :class:`~bishtorch.scene.tabletop.Scene`; when given, a cluster matched to object ``k``
            takes that object's category and label names.

    Returns:
        The :class:`Segmentation`.

    Raises:
        ValueError: an empty map or no table plane.
    """
    if len(surfels) == 0:
        raise ValueError("empty surfel map")
    plane, inliers = fit_table_plane(surfels.points, cfg)
    height = surfels.points.double().cpu() @ plane[:3] + plane[3]
    above = (height > cfg.th_plane) & ~inliers.cpu()
    idx = torch.nonzero(above).flatten()
    cluster_of = torch.full((len(surfels),), -1, dtype=torch.long)
    clusters: list[Cluster] = []
    if len(idx):
        sub = euclidean_clusters(surfels.points[idx], cfg.th_cl, cfg.min_cluster_size, cfg.max_cluster_size).cpu()
        cluster_of[idx] = sub
        for c in range(int(sub.max()) + 1 if len(sub) else 0):
            rows = idx[sub == c]
            m = surfels.select(rows)
            oid, purity = _majority(m.object_id)
            category, names = "", ()
            if scene is not None and 1 <= oid <= len(scene.objects):
                category, names = scene.objects[oid - 1].category, tuple(scene.objects[oid - 1].mesh.label_names)
            cloud = m.to_cloud(f"cluster{c}", category, names)
            cloud.labels = torch.where(m.object_id == oid, m.part_label, -1)  # other objects' labels: unknown
            clusters.append(Cluster(cloud, rows, oid, purity))
    return Segmentation(plane, inliers.cpu(), above, cluster_of, clusters)
