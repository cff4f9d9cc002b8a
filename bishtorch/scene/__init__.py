"""Simulation of eye-in-hand scanning (layer 3): tabletop scenes, ray-cast depth frames, sensor noise, the scan path
and simulated scans. The camera model and the frame types are :mod:`bishtorch.sensor`; recordings are
:mod:`bishtorch.io.recording`; the scene-to-grasp flow is :mod:`bishtorch.task`."""

from bishtorch.scene.depth import render_depth
from bishtorch.scene.noise import NoiseCfg, apply_noise, depth_edge_mask
from bishtorch.scene.scan import capture_times, simulate_scan
from bishtorch.scene.scan_path import ScanPath, ScanPathCfg, load_scan_cfg, make_scan_path, partial_path, scan_goals
from bishtorch.scene.tabletop import TABLE_ID, Scene, SceneCfg, SceneObject, make_scene

__all__ = [
    "NoiseCfg", "ScanPath", "ScanPathCfg", "Scene", "SceneCfg", "SceneObject", "TABLE_ID", "apply_noise",
    "capture_times", "depth_edge_mask", "load_scan_cfg", "make_scan_path", "make_scene", "partial_path",
    "render_depth", "scan_goals", "simulate_scan",
]
