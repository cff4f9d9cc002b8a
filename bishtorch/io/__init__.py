"""Files (layer 2): scan recordings (MCAP, :mod:`bishtorch.io.recording`), point clouds (PLY / PCD) and meshes."""

from bishtorch.io.clouds import read_point_cloud, write_point_cloud
from bishtorch.io.recording import (
    Recording,
    RecordingError,
    RecordingWriter,
    append_derived,
    read_recording,
    recording_to_scan,
    write_recording,
)

__all__ = ["Recording", "RecordingError", "RecordingWriter", "append_derived", "read_point_cloud", "read_recording",
           "recording_to_scan", "write_point_cloud", "write_recording"]
