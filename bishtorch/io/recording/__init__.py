"""Tabletop scans as MCAP recordings with Foxglove's schemas: write, read back, validate.

One file per scan. Messages are protobuf-encoded Foxglove well-known schemas (``foxglove-schemas-protobuf``,
written through ``mcap-protobuf-support``), so the file opens in Foxglove as is (3D panel: transforms, depth as
a camera image, point clouds; Image panel: the depth and label images). ``log_time`` = ``publish_time`` =
the message's own ``timestamp`` = capture time [ns]. A real robot's recording in this layout (depth from the
camera driver, ``/tf`` from the FK of the measured joints, the hand-eye calibration on ``/tf_static``) runs
through :func:`read_recording` unchanged; ground-truth images and derived data are optional.

Layout (the README has it as a table); topic: schema, content:

- ``/tf_static``: foxglove.FrameTransforms, once at the first frame's time: ``world -> base_link`` (the robot
  base in the world, identity by default) and any other fixed transform (e.g. a hand-eye ``flange ->
  camera_optical``). Valid at all times.
- ``/tf``: foxglove.FrameTransforms, per frame, stamped with the frame's time: the moving transform(s) of the
  chain, here ``base_link -> camera_optical``. A robot may instead publish ``base_link -> flange`` (FK of the
  measured joints) with ``flange -> camera_optical`` on ``/tf_static``: the reader composes the chain.
- ``/camera/calibration``: foxglove.CameraCalibration, per frame: ``width``, ``height``, ``K``, ``P``,
  ``R = I``, ``distortion_model = "plumb_bob"``, ``D = 0``.
- ``/camera/depth``: foxglove.RawImage, per frame, ``frame_id = camera_optical``: ``32FC1`` z-depth in metres
  (default, exact round trip) or ``16UC1`` millimetres (rounded); ``0`` = no return (NaN, inf and negative depth
  read as ``0``). The data must be exactly ``height * step`` bytes, ``step`` the row of the announced encoding
  padded by less than 64 bytes (a ``16UC1`` frame carrying float32 data is a ``RecordingError``).
- ``/camera/object_id`` (optional, simulated scans): foxglove.RawImage ``16UC1``, stored value = ``object_id
  + 1`` (``0`` no return, ``1`` table, ``k + 1`` object ``k``).
- ``/camera/part_label`` (optional): foxglove.RawImage ``16UC1``, stored value = ``part_label + 1`` (``0`` none).
- ``/joint_states`` (optional): foxglove.JointStates, per frame: ``joint_1 .. joint_6``
  (:data:`bishtorch.robot.urdf.ARM_JOINTS`), positions [rad].
- ``/map/fused`` (optional derived ``fused``, a :class:`SurfelMap`): foxglove.PointCloud in ``world``, float32
  ``x y z normal_x normal_y normal_z radius``, int32 ``object_id part_label``.
- ``/map/clusters`` (optional derived ``clusters``): foxglove.PointCloud, float32 ``x y z``, int32 ``cluster``
  (rows of ``/map/fused``, ``-1`` none); the table plane in the metadata.
- ``/segmentation/parts`` (optional derived ``parts``, the segmented objects): foxglove.PointCloud, float32
  ``x y z normal_* radius``, int32 ``part_label cluster``; names / categories / label names in the metadata.

Frames: ``world`` (root) -> ``base_link`` -> ... -> ``camera_optical`` (``z`` forward, ``x`` right, ``y`` down).
A pose read back is ``world <- camera_optical`` (float64), the product of the chain at the frame's time. A
``/tf`` transform matches a frame when its timestamp equals the frame's (or lies within ``pose_tolerance_ns``).

Pixel convention: ``CameraCalibration.K`` follows ROS / OpenCV (pixel centres at integer coordinates), while
:class:`~bishtorch.sensor.camera.CameraCfg` puts them at ``u + 0.5``; so ``K = [fx, 0, cx - 0.5; 0, fy, cy - 0.5;
0, 0, 1]`` in the file. ``min_range``, ``max_range`` and ``baseline`` have no Foxglove field: they are in the
``bishtorch`` metadata record (a recording without it gets :class:`CameraCfg`'s defaults).

File-level metadata record ``bishtorch``: ``layout`` (version), ``depth_encoding``, ``camera`` (JSON of the
:class:`CameraCfg`), ``versions`` (JSON of :func:`bishtorch.provenance.versions`); optional entries of simulated
scans: ``scan_start_ns`` (time origin of the capture times), ``noisy``, ``noise_seed``, ``scene_objects`` (JSON list
of ``{object_id, name, category}``, the ground truth of the object ids); ``bishtorch.derived.<name>`` records for
derived data. New derived kinds (grasps, paths as foxglove.SceneUpdate) plug in through :func:`register_derived`.

The scene pipeline's input is :func:`recording_to_scan` (a :class:`bishtorch.sensor.frames.Scan` and the
camera); :func:`append_derived` copies a recording with its derived data (fused map, clusters, parts) added.
"""

from bishtorch.io.recording.derived import DerivedKind, register_derived
from bishtorch.io.recording.messages import LAYOUT_VERSION, TOPICS, RecordingError
from bishtorch.io.recording.reader import Recording, read_recording, recording_to_scan
from bishtorch.io.recording.writer import RecordingWriter, append_derived, write_recording

__all__ = [
    "LAYOUT_VERSION", "TOPICS", "Recording", "RecordingError", "RecordingWriter", "DerivedKind",
    "register_derived", "write_recording", "read_recording", "recording_to_scan", "append_derived",
]
