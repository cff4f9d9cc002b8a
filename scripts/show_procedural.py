"""Render a picture grid of procedural objects (rows: categories, columns: objects), coloured by part.

Each object is drawn as a z-buffered orthographic point splat of its surface, shaded by the surface
normal, from an oblique view (and, with ``--side``, also from the side, looking along +y).

Usage:
    python scripts/show_procedural.py /tmp/procedural.png [--per-category 4] [--seed 0] [--side]
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from bishtorch.data.procedural import CATEGORIES, make_dataset  # noqa: E402

PART_COLORS = np.array([[0.25, 0.45, 0.85], [0.9, 0.35, 0.2], [0.3, 0.75, 0.3], [0.8, 0.7, 0.2]])


def splat(mesh, azim_deg: float, elev_deg: float, res: int = 220, n_points: int = 60000) -> np.ndarray:
    """Orthographic z-buffered point splat, ``[res, res, 3]`` RGB in [0, 1] (white background)."""
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    pts, fid = trimesh.sample.sample_surface(tm, n_points, seed=0)
    nrm = tm.face_normals[fid]
    lab = mesh.face_labels[fid]
    az, el = np.deg2rad(azim_deg), np.deg2rad(elev_deg)
    view = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])  # camera looks along
    right = np.cross(view, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, view)
    u, v, d = pts @ right, pts @ up, pts @ view
    u, v = u - 0.5 * (u.min() + u.max()), v - 0.5 * (v.min() + v.max())
    half = 0.55 * max(np.ptp(u), np.ptp(v))
    col = np.clip(((u / half + 1) * 0.5 * (res - 1)).round().astype(int), 0, res - 1)
    row = np.clip(((1 - v / half) * 0.5 * (res - 1)).round().astype(int), 0, res - 1)
    light = -view + 0.6 * up
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.abs(nrm @ light)
    rgb = PART_COLORS[lab % len(PART_COLORS)] * shade[:, None]
    img = np.ones((res, res, 3))
    rr, cc, dd, ii = [], [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            rr.append(np.clip(row + dr, 0, res - 1))
            cc.append(np.clip(col + dc, 0, res - 1))
            dd.append(d)
            ii.append(np.arange(len(d)))
    rr, cc, dd, ii = map(np.concatenate, (rr, cc, dd, ii))
    order = np.lexsort((dd, rr * res + cc))
    pix = (rr * res + cc)[order]
    first = np.concatenate([[True], pix[1:] != pix[:-1]])
    sel = order[first]
    img[rr[sel], cc[sel]] = rgb[ii[sel]]
    return img


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="output PNG path")
    ap.add_argument("--per-category", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--side", action="store_true", help="add a side view (x-z) row per category")
    args = ap.parse_args()

    cats = list(CATEGORIES)
    objs = make_dataset(cats, per_category=args.per_category, seed=args.seed)
    views = [(-55.0, 25.0)] + ([(-90.0, 0.0)] if args.side else [])
    elev_boost = {"hammer": 35.0}  # look down more on objects lying flat
    n_rows, n_cols = len(cats) * len(views), args.per_category
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(2.4 * n_cols, 2.4 * n_rows), squeeze=False)
    for ci, cat in enumerate(cats):
        row_objs = [o for o in objs if o.category == cat]
        for vi, (az, el) in enumerate(views):
            for j, o in enumerate(row_objs):
                ax = axes[ci * len(views) + vi, j]
                ax.imshow(splat(o, az, el + (elev_boost.get(cat, 0.0) if vi == 0 else 0.0)))
                ext = np.ptp(o.vertices, 0) * 100
                ax.set_title(f"{o.name} {ext[0]:.0f}x{ext[1]:.0f}x{ext[2]:.0f}cm\n{len(o.faces)} faces",
                             fontsize=7)
                ax.axis("off")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
