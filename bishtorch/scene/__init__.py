"""Simulated eye-in-hand scanning: camera model, scan path, tabletop scenes, depth frames and sensor noise."""

from bishtorch.scene.camera import (
    CameraCfg,
    backproject,
    load_camera_cfg,
    look_at,
    pixel_rays,
    project,
    transform_points,
)
from bishtorch.scene.depth import NO_RETURN, Frame, render_depth
from bishtorch.scene.noise import NoiseCfg, apply_noise, depth_edge_mask
from bishtorch.scene.scan_path import ScanPath, ScanPathCfg, load_scan_cfg, make_scan_path, partial_path, scan_goals
from bishtorch.scene.tabletop import TABLE_ID, Scene, SceneCfg, SceneObject, make_scene

__all__ = [
    "CameraCfg", "Frame", "NO_RETURN", "NoiseCfg", "ScanPath", "ScanPathCfg", "Scene", "SceneCfg", "SceneObject",
    "TABLE_ID", "apply_noise", "backproject", "depth_edge_mask", "load_camera_cfg", "load_scan_cfg", "look_at",
    "make_scan_path", "make_scene", "partial_path", "pixel_rays", "project", "render_depth", "scan_goals",
    "transform_points",
]
