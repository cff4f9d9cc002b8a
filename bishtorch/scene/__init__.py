"""Simulated eye-in-hand scanning: camera model, scan path, tabletop scenes, depth frames, sensor noise, and scan
recordings (MCAP); the scene pipeline is :mod:`bishtorch.scene.pipeline`."""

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
from bishtorch.scene.recording import (
    RecordingError,
    append_derived,
    read_recording,
    recording_to_scan,
    write_recording,
)
from bishtorch.scene.scan_path import ScanPath, ScanPathCfg, load_scan_cfg, make_scan_path, partial_path, scan_goals
from bishtorch.scene.tabletop import TABLE_ID, Scene, SceneCfg, SceneObject, make_scene

__all__ = [
    "CameraCfg", "Frame", "NO_RETURN", "NoiseCfg", "RecordingError", "ScanPath", "ScanPathCfg", "Scene", "SceneCfg",
    "SceneObject", "TABLE_ID", "append_derived", "apply_noise", "backproject", "depth_edge_mask", "load_camera_cfg",
    "load_scan_cfg", "look_at", "make_scan_path", "make_scene", "partial_path", "pixel_rays", "project",
    "read_recording", "recording_to_scan", "render_depth", "scan_goals", "transform_points", "write_recording",
]
