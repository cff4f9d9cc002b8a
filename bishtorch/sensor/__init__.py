"""The sensor's data (layer 1): the pinhole camera model and the frame types (depth frames, a scan, a fused surfel
map, :class:`SceneError`)."""

from bishtorch.sensor.camera import (
    CameraCfg,
    backproject,
    load_camera_cfg,
    look_at,
    pixel_rays,
    project,
    transform_points,
)
from bishtorch.sensor.frames import NO_RETURN, Frame, Scan, SceneError, SurfelMap, stack_frames

__all__ = ["CameraCfg", "Frame", "NO_RETURN", "Scan", "SceneError", "SurfelMap", "backproject", "load_camera_cfg",
           "look_at", "pixel_rays", "project", "stack_frames", "transform_points"]
