"""Simulate the eye-in-hand scan of a two-object tabletop and write a contact sheet and the fused points.

    .venv/bin/python scripts/show_scan.py /tmp/scan/sheet.png /tmp/scan/points.ply [--noise/--no-noise]

The PNG has one tile per scan pose and three rows per pose block: colour-mapped depth (black = no return),
object ids (table grey, objects in palette colours), part labels. The PLY is the union of the back-projected
points of all frames in the robot frame, coloured by part label (table grey).
"""

import argparse
from pathlib import Path

import cv2
import numpy as np
import torch

from bishtorch.data.procedural import make_object
from bishtorch.io.clouds import write_point_cloud
from bishtorch.scene import NoiseCfg, apply_noise, load_scan_cfg, make_scan_path, make_scene, render_depth
from bishtorch.sensor import backproject, load_camera_cfg, transform_points
from bishtorch.viz import PALETTE, image_grid, put_title, write_png

ROOT = Path(__file__).resolve().parents[1]
TABLE_GREY = np.array([170, 170, 170], np.uint8)


def colour_depth(depth: np.ndarray, lo: float, hi: float) -> np.ndarray:
    d = np.clip((depth - lo) / (hi - lo), 0, 1)
    rgb = cv2.applyColorMap((255 * (1 - d)).astype(np.uint8), cv2.COLORMAP_JET)[..., ::-1].copy()
    rgb[depth <= 0] = 0
    return rgb


def colour_ids(ids: np.ndarray, table_grey: bool) -> np.ndarray:
    out = np.zeros(ids.shape + (3,), np.uint8)
    if table_grey:
        out[ids == 0] = TABLE_GREY
        fg = ids > 0
        out[fg] = PALETTE[(ids[fg] - 1) % len(PALETTE)]
    else:
        fg = ids >= 0
        out[fg] = PALETTE[ids[fg] % len(PALETTE)]
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("png", type=Path)
    ap.add_argument("ply", type=Path)
    ap.add_argument("--objects", nargs=2, default=["jug", "cup"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--tile", type=int, default=4, help="downsampling factor of the sheet tiles")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    cam = load_camera_cfg(ROOT / "configs/camera/astra_s.yaml")
    path = make_scan_path(load_scan_cfg(ROOT / "configs/scan/default.yaml"))
    objs = [make_object(c, args.seed + i) for i, c in enumerate(args.objects)]
    scene = make_scene(objs, seed=args.seed)
    frames = render_depth(scene, cam, path.camera_poses)
    if args.noise:
        frames = apply_noise(frames, cam, NoiseCfg(), seed=args.seed)

    tiles = []
    s = args.tile
    for i in range(len(frames)):
        f = frames[i]
        d, o, p = f.depth.numpy(), f.object_id.numpy(), f.part_label.numpy()
        row = np.concatenate([colour_depth(d, cam.min_range, 1.2), colour_ids(o, True), colour_ids(p, False)], 1)
        row = cv2.resize(row, (row.shape[1] // s, row.shape[0] // s), interpolation=cv2.INTER_NEAREST)
        tiles.append(put_title(row, f"pose {i}: depth | object id | part label", 20))
    write_png(args.png, image_grid(np.stack(tiles), ncols=2, pad=4))

    pts = transform_points(frames.pose, backproject(frames.depth.double(), cam))  # [P, H, W, 3]
    valid = frames.valid()
    xyz = pts[valid].numpy()
    lab, oid = frames.part_label[valid].numpy(), frames.object_id[valid].numpy()
    rgb = np.where((oid == 0)[:, None], TABLE_GREY, PALETTE[np.maximum(lab, 0) % len(PALETTE)])
    write_point_cloud(args.ply, xyz, rgb)
    print(f"{len(frames)} frames, {valid.sum().item()} points; objects at "
          f"{[tuple(np.round(o.pose[:2, 3], 3)) for o in scene.objects]} -> {args.png}, {args.ply}")


if __name__ == "__main__":
    main()
