"""Pictures of a segmented scene (``scene.png``) and of a planned grasp (``grasp.png``), matplotlib, written
atomically."""

from pathlib import Path

import numpy as np
import torch

from bishtorch import viz
from bishtorch.grasp import HandCfg
from bishtorch.pipeline.segmenter import BishSegmenter
from bishtorch.provenance import write_bytes
from bishtorch.sensor.camera import CameraCfg
from bishtorch.task.flow import SceneResult
from bishtorch.task.grasping import TaskResult
from bishtorch.task.records import grasp_boxes

__all__ = ["scene_colors", "scene_picture", "grasp_picture"]


GREY = np.array([175, 175, 175], np.uint8)        # points outside every cluster


DARK = np.array([60, 60, 60], np.uint8)           # cluster points without a part label ("white" votes)


def scene_colors(run_: SceneResult) -> np.ndarray:
    """``[N, 3]`` uint8 colour of every map point: predicted part of its cluster, grey outside clusters."""
    col = np.tile(GREY, (len(run_.surfels), 1))
    for r, cl in zip(run_.clusters, run_.segmentation.clusters, strict=True):
        lab = r.labels.cpu().numpy()
        c = viz.PALETTE[np.maximum(lab, 0) % len(viz.PALETTE)].copy()
        c[lab < 0] = DARK
        col[cl.index.cpu().numpy()] = c
    return col


def _points_shown(run_: SceneResult, max_background: int):
    """``(points [N, 3], colours [N, 3] in [0, 1], in-cluster mask [N], rows drawn)``: the cluster points and at
    most ``max_background`` others (seeded sample), background first."""
    P = run_.surfels.points.double().numpy()
    col = scene_colors(run_).astype(np.float64) / 255.0
    in_cluster = np.zeros(len(P), bool)
    for cl in run_.segmentation.clusters:
        in_cluster[cl.index.cpu().numpy()] = True
    bg = np.nonzero(~in_cluster)[0]
    if len(bg) > max_background:
        bg = np.sort(np.random.default_rng(0).choice(bg, max_background, replace=False))
    return P, col, in_cluster, np.concatenate([bg, np.nonzero(in_cluster)[0]])


def scene_picture(path: Path, run_: SceneResult, segmenter: BishSegmenter, cam: CameraCfg, poses: torch.Tensor,
                  title: str) -> Path:
    """``scene.png``: the map seen from the middle scan pose and from above, clusters coloured by predicted part
    and named with their predicted categories."""
    plt = viz.pyplot()
    from matplotlib.patches import Patch

    P, col, in_cluster, show = _points_shown(run_, 20000)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5.6), gridspec_kw={"width_ratios": [1.35, 1]})
    # From the scan pose that sees every cluster closest to its optical axis (pinhole projection, far points
    # drawn first).
    Ts = poses.double().cpu().numpy()
    ends = np.concatenate([np.stack([cl.cloud.points.double().numpy().min(0), cl.cloud.points.double().numpy().max(0)])
                           for cl in run_.segmentation.clusters])                        # [2 K, 3] box corners
    rel = np.einsum("pij,pki->pkj", Ts[:, :3, :3], ends[None] - Ts[:, None, :3, 3])     # camera frame, [P, 2K, 3]
    z = np.maximum(rel[..., 2], 1e-6)
    off = np.maximum(np.abs(rel[..., 0]) / z * cam.fx / (cam.width / 2),     # 1 = at the image border
                     np.abs(rel[..., 1]) / z * cam.fy / (cam.height / 2))
    best = int(np.argmin(np.where((rel[..., 2] > 0).all(1), off.max(1), np.inf)))
    T = Ts[best]
    pc = (P[show] - T[:3, 3]) @ T[:3, :3]
    ok = pc[:, 2] > 1e-3
    idx, pc = show[ok], pc[ok]
    u, v = cam.fx * pc[:, 0] / pc[:, 2] + cam.cx, cam.fy * pc[:, 1] / pc[:, 2] + cam.cy
    order = np.argsort(-pc[:, 2])
    big = in_cluster[idx[order]]
    ax0.scatter(u[order], v[order], c=col[idx[order]], s=np.where(big, 3.0, 1.0), marker=".", linewidths=0)
    ax0.set_xlim(0, cam.width)
    ax0.set_ylim(cam.height, 0)
    ax0.set_aspect("equal")
    ax0.set_xticks([])
    ax0.set_yticks([])
    ax0.set_title(f"from scan pose {best}")
    # From above.
    ax1.scatter(P[show, 0], P[show, 1], c=col[show], s=np.where(in_cluster[show], 2.0, 0.5), marker=".",
                linewidths=0)
    ax1.set_aspect("equal")
    ax1.set_xlabel("x [m]")
    ax1.set_ylabel("y [m]")
    ax1.set_title("from above (robot frame)")
    handles = []
    for r, cl in zip(run_.clusters, run_.segmentation.clusters, strict=True):
        c = cl.cloud.points.double().numpy()
        text = f"{r.cloud.name}: {r.category}"
        ctr = c.mean(0)
        ax1.annotate(text, (ctr[0], ctr[1]), xytext=(0, 12), textcoords="offset points", ha="center", fontsize=9,
                     bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8})
        top = c[np.argmax(c[:, 2])]
        tc = (top - T[:3, 3]) @ T[:3, :3]
        if tc[2] > 1e-3:
            ax0.annotate(text, (cam.fx * tc[0] / tc[2] + cam.cx, cam.fy * tc[1] / tc[2] + cam.cy), xytext=(0, 10),
                         textcoords="offset points", ha="center", fontsize=9,
                         bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8})
        names = segmenter.bank.label_names[r.category]
        for k in sorted(k for k in set(r.labels.cpu().tolist()) if k >= 0):
            handles.append(Patch(color=viz.PALETTE[k % len(viz.PALETTE)] / 255.0,
                                 label=f"{r.cloud.name} {r.category}: {names[k] if k < len(names) else k}"))
    if handles:
        ax1.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return write_bytes(path, viz.figure_png(fig))


def _box_edges(B: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``[12, 2, 3]`` edges of a box."""
    c = np.array([[i, j, k] for i in (-0.5, 0.5) for j in (-0.5, 0.5) for k in (-0.5, 0.5)]) * s
    w = c @ B[:3, :3].T + B[:3, 3]
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.stack([w[[a, b]] for a, b in pairs])


def grasp_picture(path: Path, run_: SceneResult, res: TaskResult, hand: HandCfg, path_xyz: np.ndarray | None,
                  title: str) -> Path:
    """``grasp.png``: the segmented scene from above (x-y) and from the side (x-z) with the chosen grasp's boxes,
    frame and tool path (when one was planned)."""
    plt = viz.pyplot()
    P, col, in_cluster, show = _points_shown(run_, 15000)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.4))
    boxes = grasp_boxes(res.grasp, hand) if res.grasp is not None else []
    T = None if res.grasp is None else res.grasp.detach().cpu().double().numpy()
    for ax, (a, b), name in zip(axes, ((0, 1), (0, 2)), ("from above", "from the side"), strict=True):
        order = show if a == 0 and b == 1 else show[np.argsort(P[show, 1])[::-1]]     # side: far (+y) first
        ax.scatter(P[order, a], P[order, b], c=col[order], s=np.where(in_cluster[order], 2.0, 0.5), marker=".",
                   linewidths=0)
        for B, s in boxes:
            for e in _box_edges(B, s):
                ax.plot(e[:, a], e[:, b], color="black", lw=1.0)
        if T is not None:
            for k, c in enumerate(("red", "green", "blue")):
                tip = T[:3, 3] + 0.05 * T[:3, k]
                ax.plot([T[a, 3], tip[a]], [T[b, 3], tip[b]], color=c, lw=2)
        if path_xyz is not None:
            ax.plot(path_xyz[:, a], path_xyz[:, b], color="tab:blue", lw=1, ls="--", label="tool path")
            ax.legend(loc="upper right", fontsize=8)
        if res.target_cluster >= 0:
            c = run_.segmentation.clusters[res.target_cluster].cloud.points.double().numpy()
            lo, hi = c.min(0) - 0.12, c.max(0) + 0.12
            if path_xyz is not None:
                lo, hi = np.minimum(lo, path_xyz.min(0) - 0.02), np.maximum(hi, path_xyz.max(0) + 0.02)
            ax.set_xlim(lo[a], hi[a])
            ax.set_ylim(lo[b], hi[b])
        ax.set_aspect("equal")
        ax.set_xlabel("xyz"[a] + " [m]")
        ax.set_ylabel("xyz"[b] + " [m]")
        ax.set_title(name)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return write_bytes(path, viz.figure_png(fig))
