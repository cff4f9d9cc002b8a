"""Point cloud files (PLY / PCD through Open3D), written atomically."""

from pathlib import Path

import numpy as np

from bishtorch.errors import FileFormatError
from bishtorch.io.ply import check_ply_body, read_ply_header
from bishtorch.provenance import atomic_path


def write_point_cloud(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None,
                      normals: np.ndarray | None = None) -> Path:
    """Write ``[N, 3]`` points (optional ``[N, 3]`` uint8 RGB colours and normals) to a .ply or .pcd file."""
    import open3d as o3d

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if colors is not None:
        pc.colors = o3d.utility.Vector3dVector(np.asarray(colors, dtype=np.float64) / 255.0)
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=np.float64))
    with atomic_path(path, ".tmp" + path.suffix) as tmp:
        if not o3d.io.write_point_cloud(str(tmp), pc, write_ascii=False):
            raise OSError(f"{path}: Open3D could not write the point cloud")
    return path


def read_point_cloud(path: str | Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Read a .ply / .pcd file -> ``(points [N,3], colors [N,3] uint8 or None, normals [N,3] or None)``.

    A PLY's header is checked first (:mod:`bishtorch.io.ply`: types, counts, the body's size); then every
    announced vertex must have been read, with finite coordinates and normals.

    Raises:
        FileFormatError: a file that cannot be read faithfully (:class:`~bishtorch.io.ply.PlyFormatError` for PLY).
    """
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such point cloud file")
    want = None
    if path.suffix.lower() == ".ply":
        data = path.read_bytes()
        head = read_ply_header(data, path)
        check_ply_body(data, head, path)
        want = next((e.count for e in head.elements if e.name == "vertex"), 0)
    pc = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pc.points)
    if len(pts) == 0 or (want is not None and len(pts) != want):
        raise FileFormatError(f"{path}: {len(pts)} points read" + ("" if want is None else f", {want} announced"))
    colors = (np.asarray(pc.colors) * 255).round().astype(np.uint8) if pc.has_colors() else None
    normals = np.asarray(pc.normals) if pc.has_normals() else None
    for what, a in (("points", pts), ("normals", normals)):
        if a is not None and not np.isfinite(a).all():
            raise FileFormatError(f"{path}: {int((~np.isfinite(a)).any(1).sum())} {what} are NaN or infinite")
    return pts, colors, normals
