"""The files of a segmented scene and of a grasp, all or none: staged in a temporary folder, then renamed."""

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch

from bishtorch.grasp import HandCfg
from bishtorch.io.clouds import write_point_cloud
from bishtorch.io.recording import append_derived
from bishtorch.pipeline.segmenter import BishSegmenter
from bishtorch.sensor.camera import CameraCfg
from bishtorch.task.flow import SceneResult
from bishtorch.task.grasping import TaskResult
from bishtorch.task.pictures import grasp_picture, scene_colors, scene_picture
from bishtorch.task.records import grasp_boxes, part_clouds

__all__ = ["publish_staged", "write_scene_files", "write_grasp_files"]


def write_scene_files(out: Path, names: dict[str, str], run_: SceneResult, segmenter: BishSegmenter, cam: CameraCfg,
                      poses: torch.Tensor, recording: Path, title: str, mcap_metadata: dict | None = None
                      ) -> dict[str, Path]:
    """Write the picture, the coloured PLY and the recording with derived data into ``out``, all or none: staged
    in a temporary folder of ``out``, then renamed into place. ``names``: file name per kind (``png``, ``ply``,
    ``mcap``). Returns the paths by kind."""
    def write(stage: Path) -> dict[str, Path]:
        m = run_.surfels
        return {
            "png": scene_picture(stage / names["png"], run_, segmenter, cam, poses, title),
            "ply": write_point_cloud(stage / names["ply"], m.points.double().numpy(), scene_colors(run_),
                                     m.normals.double().numpy()),
            "mcap": append_derived(recording, stage / names["mcap"],
                                   {"fused": m, "clusters": run_.segmentation, "parts": part_clouds(run_, segmenter)},
                                   metadata=mcap_metadata),
        }

    return publish_staged(out, write)


def publish_staged(out: Path, write) -> dict[str, Path]:
    """All or none: ``write(stage)`` writes files into a temporary folder of ``out`` and returns their paths by
    kind; they are then renamed into ``out`` (the folder is removed either way). Returns the final paths."""
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".staging-", dir=out))
    try:
        staged = write(stage)
        final = {}
        for k, p in staged.items():
            final[k] = out / p.name
            os.replace(p, final[k])
        return final
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def write_grasp_files(out: Path, run_: SceneResult, segmenter: BishSegmenter, res: TaskResult, hand: HandCfg,
                      path_xyz: np.ndarray | None, recording: Path | None, title: str,
                      mcap_metadata: dict | None = None) -> dict[str, Path]:
    """``grasp.png`` and (with ``recording``) ``grasp.mcap`` into ``out``, all or none (staged, then renamed)."""
    def write(stage: Path) -> dict[str, Path]:
        staged = {"png": grasp_picture(stage / "grasp.png", run_, res, hand, path_xyz, title)}
        if recording is not None:
            derived = {"fused": run_.surfels, "clusters": run_.segmentation, "parts": part_clouds(run_, segmenter)}
            if res.planned:
                derived["grasp"] = {"pose": res.grasp, "boxes": grasp_boxes(res.grasp, hand), "path": path_xyz,
                                    "trajectory": res.trajectory}
            staged["mcap"] = append_derived(recording, stage / "grasp.mcap", derived, metadata=mcap_metadata)
        return staged

    return publish_staged(out, write)
