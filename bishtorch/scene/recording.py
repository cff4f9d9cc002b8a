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
  (default, exact round trip) or ``16UC1`` millimetres (rounded); ``0`` = no return (NaN / inf read as ``0``).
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
:class:`~bishtorch.scene.camera.CameraCfg` puts them at ``u + 0.5``; so ``K = [fx, 0, cx - 0.5; 0, fy, cy - 0.5;
0, 0, 1]`` in the file. ``min_range``, ``max_range`` and ``baseline`` have no Foxglove field: they are in the
``bishtorch`` metadata record (a recording without it gets :class:`CameraCfg`'s defaults).

File-level metadata record ``bishtorch``: ``layout`` (version), ``depth_encoding``, ``camera`` (JSON of the
:class:`CameraCfg`), ``versions`` (JSON of :func:`bishtorch.provenance.versions`); optional entries of simulated
scans: ``scan_start_ns`` (time origin of the capture times), ``noisy``, ``noise_seed``, ``scene_objects`` (JSON list
of ``{object_id, name, category}``, the ground truth of the object ids); ``bishtorch.derived.<name>`` records for
derived data. New derived kinds (grasps, paths as foxglove.SceneUpdate) plug in through :func:`register_derived`.

The scene pipeline's input is :func:`recording_to_scan` (a :class:`bishtorch.scene.pipeline.Scan` and the
camera); :func:`append_derived` copies a recording with its derived data (fused map, clusters, parts) added.
"""

import json
import math
import os
import struct
import tempfile
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from bishtorch.scene.camera import CameraCfg
from bishtorch.scene.depth import NO_RETURN, Frame
from bishtorch.scene.fusion import SurfelMap
from bishtorch.structures import SurfelCloud

__all__ = [
    "LAYOUT_VERSION", "TOPICS", "Recording", "RecordingError", "RecordingWriter", "DerivedKind",
    "register_derived", "write_recording", "read_recording", "recording_to_scan", "append_derived",
]

LAYOUT_VERSION = "1"
WORLD, BASE, CAMERA = "world", "base_link", "camera_optical"
TOPICS = {
    "tf_static": "/tf_static",
    "tf": "/tf",
    "calibration": "/camera/calibration",
    "depth": "/camera/depth",
    "object_id": "/camera/object_id",
    "part_label": "/camera/part_label",
    "joint_states": "/joint_states",
}
REQUIRED = ("depth", "calibration", "tf")
_SCHEMA_OF = {
    "tf_static": ("foxglove.FrameTransforms", "foxglove.FrameTransform"),
    "tf": ("foxglove.FrameTransforms", "foxglove.FrameTransform"),
    "calibration": ("foxglove.CameraCalibration",),
    "depth": ("foxglove.RawImage",),
    "object_id": ("foxglove.RawImage",),
    "part_label": ("foxglove.RawImage",),
    "joint_states": ("foxglove.JointStates",),
}
_DEPTH_ENCODINGS = ("32FC1", "16UC1")


class RecordingError(ValueError):
    """A recording that cannot be read as a scan; the message names the file and what is wrong."""


# ----------------------------------------------------------------------------------------------------------------
# Protobuf message classes and small conversions
# ----------------------------------------------------------------------------------------------------------------

def _pb():
    """The Foxglove protobuf classes (imported lazily: protobuf is only needed for recordings)."""
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.JointState_pb2 import JointState
    from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
    from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    return dict(CameraCalibration=CameraCalibration, FrameTransform=FrameTransform, FrameTransforms=FrameTransforms,
                JointState=JointState, JointStates=JointStates, PackedElementField=PackedElementField,
                PointCloud=PointCloud, RawImage=RawImage, SceneUpdate=SceneUpdate)


def _stamp(ns: int):
    from google.protobuf.timestamp_pb2 import Timestamp

    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _ns(ts) -> int:
    return int(ts.seconds) * 1_000_000_000 + int(ts.nanos)


def _mat_to_quat(R: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation matrix -> unit quaternion ``(x, y, z, w)`` with ``w >= 0`` (Shepperd's method, float64)."""
    m = R
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return tuple(float(v) for v in q)


def _quat_to_mat(x: float, y: float, z: float, w: float) -> np.ndarray:
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n > 0 or not math.isfinite(n):
        raise ValueError(f"invalid quaternion {(x, y, z, w)}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _rigid_inverse(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _transform_msg(ns: int, parent: str, child: str, T: np.ndarray):
    """``foxglove.FrameTransform``: ``T`` = ``parent <- child`` (the child frame's pose in the parent)."""
    pb = _pb()
    qx, qy, qz, qw = _mat_to_quat(T[:3, :3])
    return pb["FrameTransform"](timestamp=_stamp(ns), parent_frame_id=parent, child_frame_id=child,
                                translation=dict(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
                                rotation=dict(x=qx, y=qy, z=qz, w=qw))


def _transform_matrix(tf) -> np.ndarray:
    T = np.eye(4)
    r, t = tf.rotation, tf.translation
    T[:3, :3] = _quat_to_mat(r.x, r.y, r.z, r.w) if tf.HasField("rotation") else np.eye(3)
    T[:3, 3] = (t.x, t.y, t.z)
    return T


def _calibration_msg(ns: int, cam: CameraCfg, frame_id: str):
    cx, cy = cam.cx - 0.5, cam.cy - 0.5  # ROS / OpenCV: pixel centres at integer coordinates
    K = [cam.fx, 0.0, cx, 0.0, cam.fy, cy, 0.0, 0.0, 1.0]
    P = [cam.fx, 0.0, cx, 0.0, 0.0, cam.fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return _pb()["CameraCalibration"](timestamp=_stamp(ns), frame_id=frame_id, width=cam.width, height=cam.height,
                                      distortion_model="plumb_bob", D=[0.0] * 5, K=K,
                                      R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], P=P)


def _image_msg(ns: int, frame_id: str, img: np.ndarray, encoding: str):
    H, W = img.shape
    data = np.ascontiguousarray(img.astype(img.dtype.newbyteorder("<"), copy=False)).tobytes()
    return _pb()["RawImage"](timestamp=_stamp(ns), frame_id=frame_id, width=W, height=H, encoding=encoding,
                             step=W * img.dtype.itemsize, data=data)


def _encode_depth(depth: np.ndarray, encoding: str) -> np.ndarray:
    d = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0)
    if encoding == "32FC1":
        return d.astype(np.float32)
    mm = np.rint(d.astype(np.float64) * 1000.0)
    if mm.max(initial=0) > 65535:
        raise ValueError(f"depth {mm.max() / 1000} m does not fit 16UC1 millimetres")
    return mm.astype(np.uint16)


def _encode_ids(ids: np.ndarray, what: str) -> np.ndarray:
    ids = np.asarray(ids, np.int64)
    if ids.size and (ids.min() < -1 or ids.max() > 65534):
        raise ValueError(f"{what} must lie in [-1, 65534] to be stored as 16UC1 (value + 1)")
    return (ids + 1).astype(np.uint16)


# ----------------------------------------------------------------------------------------------------------------
# Point clouds and the derived-data hook
# ----------------------------------------------------------------------------------------------------------------

_NUMERIC = {  # numpy dtype -> Foxglove PackedElementField.NumericType
    np.dtype(np.uint8): 1, np.dtype(np.int8): 2, np.dtype(np.uint16): 3, np.dtype(np.int16): 4,
    np.dtype(np.uint32): 5, np.dtype(np.int32): 6, np.dtype(np.float32): 7, np.dtype(np.float64): 8,
}
_NUMPY = {v: k for k, v in _NUMERIC.items()}


def _cloud_msg(ns: int, frame_id: str, columns: Mapping[str, np.ndarray]):
    """``foxglove.PointCloud`` from named 1-D columns of equal length (``x``, ``y``, ``z`` first)."""
    pb = _pb()
    names = list(columns)
    if names[:3] != ["x", "y", "z"]:
        raise ValueError(f"a point cloud needs x, y, z first, got {names}")
    n = len(columns["x"])
    dt = np.dtype([(k, np.asarray(v).dtype.newbyteorder("<")) for k, v in columns.items()])
    arr = np.empty(n, dt)
    for k, v in columns.items():
        if len(v) != n:
            raise ValueError(f"column {k} has {len(v)} rows, x has {n}")
        arr[k] = v
    fields = [pb["PackedElementField"](name=k, offset=dt.fields[k][1], type=_NUMERIC[dt.fields[k][0].newbyteorder("=")])
              for k in names]
    return pb["PointCloud"](timestamp=_stamp(ns), frame_id=frame_id,
                            pose=dict(position=dict(x=0.0, y=0.0, z=0.0), orientation=dict(x=0.0, y=0.0, z=0.0, w=1.0)),
                            point_stride=dt.itemsize, fields=fields, data=arr.tobytes())


def _cloud_columns(msg) -> dict[str, np.ndarray]:
    """Named columns of a ``foxglove.PointCloud`` (copies, native byte order)."""
    stride = int(msg.point_stride)
    if stride <= 0 or len(msg.data) % stride:
        raise ValueError(f"point cloud data of {len(msg.data)} bytes is not a multiple of the stride {stride}")
    p, o = msg.pose.position, msg.pose.orientation
    if msg.HasField("pose") and (p.x, p.y, p.z, o.x, o.y, o.z) != (0, 0, 0, 0, 0, 0):
        raise ValueError("point clouds with a non-identity pose are not supported")
    raw = np.frombuffer(msg.data, np.uint8).reshape(-1, stride)
    out = {}
    for f in msg.fields:
        if f.type not in _NUMPY:
            raise ValueError(f"point cloud field {f.name!r} has an unknown type {f.type}")
        dt = _NUMPY[f.type].newbyteorder("<")
        if f.offset + dt.itemsize > stride:
            raise ValueError(f"point cloud field {f.name!r} runs past the stride")
        out[f.name] = np.ascontiguousarray(raw[:, f.offset:f.offset + dt.itemsize]).view(dt)[:, 0].astype(
            dt.newbyteorder("="))
    return out


def _surfel_columns(points, normals, radii) -> dict[str, np.ndarray]:
    p, n = np.asarray(points, np.float32), np.asarray(normals, np.float32)
    return {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "normal_x": n[:, 0], "normal_y": n[:, 1],
            "normal_z": n[:, 2], "radius": np.asarray(radii, np.float32)}


def _need(cols: Mapping[str, np.ndarray], names: Sequence[str]) -> None:
    missing = [k for k in names if k not in cols]
    if missing:
        raise ValueError(f"point cloud lacks the fields {missing}")


def _stack3(cols, a, b, c) -> Tensor:
    return torch.from_numpy(np.stack([cols[a], cols[b], cols[c]], 1).astype(np.float32))


def _int32(x, what: str) -> np.ndarray:
    x = np.asarray(x, np.int64)
    if x.size and (x.min() < -2**31 or x.max() >= 2**31):
        raise ValueError(f"{what} does not fit int32")
    return x.astype(np.int32)


def _encode_fused(m: SurfelMap, derived: Mapping[str, Any]):
    cols = _surfel_columns(m.points.cpu(), m.normals.cpu(), m.radii.cpu())
    cols["object_id"] = _int32(m.object_id.cpu(), "object_id")
    cols["part_label"] = _int32(m.part_label.cpu(), "part_label")
    return cols, {}


def _decode_fused(cols, meta) -> SurfelMap:
    _need(cols, ("normal_x", "normal_y", "normal_z", "radius", "object_id", "part_label"))
    return SurfelMap(_stack3(cols, "x", "y", "z"), _stack3(cols, "normal_x", "normal_y", "normal_z"),
                     torch.from_numpy(cols["radius"].astype(np.float32)),
                     torch.from_numpy(cols["object_id"].astype(np.int64)),
                     torch.from_numpy(cols["part_label"].astype(np.int64)))


def _encode_clusters(seg, derived: Mapping[str, Any]):
    """``seg``: a :class:`~bishtorch.scene.clusters.Segmentation` (or a ``[N]`` cluster index), rows of ``fused``."""
    fused = derived.get("fused")
    if not isinstance(fused, SurfelMap):
        raise ValueError("derived 'clusters' needs derived 'fused' (the map its rows index)")
    cluster_of = getattr(seg, "cluster_of", seg)
    cluster_of = torch.as_tensor(cluster_of).cpu()
    if cluster_of.shape != (len(fused),):
        raise ValueError(f"cluster index has shape {tuple(cluster_of.shape)}, the fused map {len(fused)} rows")
    p = fused.points.cpu().numpy().astype(np.float32)
    cols = {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "cluster": _int32(cluster_of, "cluster index")}
    plane = getattr(seg, "plane", None)
    meta = {} if plane is None else {"plane": json.dumps([float(v) for v in torch.as_tensor(plane).tolist()])}
    return cols, meta


def _decode_clusters(cols, meta) -> dict[str, Tensor | None]:
    _need(cols, ("cluster",))
    plane = meta.get("plane")
    return {"cluster_of": torch.from_numpy(cols["cluster"].astype(np.int64)),
            "plane": None if plane is None else torch.tensor(json.loads(plane), dtype=torch.float64)}


def _encode_parts(clouds, derived: Mapping[str, Any]):
    """``clouds``: the segmented objects, a :class:`SurfelCloud` or a list of them (labels = predicted parts)."""
    clouds = [clouds] if isinstance(clouds, SurfelCloud) else list(clouds)
    if not clouds:
        raise ValueError("derived 'parts' is an empty list")
    cols_list = []
    for i, c in enumerate(clouds):
        cols = _surfel_columns(c.points.cpu(), c.normals.cpu(), c.radii.cpu())
        cols["part_label"] = _int32(c.labels.cpu(), "part labels")
        cols["cluster"] = np.full(len(c), i, np.int32)
        cols_list.append(cols)
    cols = {k: np.concatenate([c[k] for c in cols_list]) for k in cols_list[0]}
    info = [{"name": c.name, "category": c.category, "label_names": list(c.label_names)} for c in clouds]
    return cols, {"clouds": json.dumps(info)}


def _decode_parts(cols, meta) -> list[SurfelCloud]:
    _need(cols, ("normal_x", "normal_y", "normal_z", "radius", "part_label", "cluster"))
    info = json.loads(meta.get("clouds", "[]"))
    k = int(cols["cluster"].max()) + 1 if len(cols["cluster"]) else len(info)
    info = info + [{"name": f"cluster{i}", "category": "", "label_names": []} for i in range(len(info), k)]
    pts, nrm = _stack3(cols, "x", "y", "z"), _stack3(cols, "normal_x", "normal_y", "normal_z")
    rad = torch.from_numpy(cols["radius"].astype(np.float32))
    lab = torch.from_numpy(cols["part_label"].astype(np.int64))
    which = torch.from_numpy(cols["cluster"].astype(np.int64))
    out = []
    for i, d in enumerate(info):
        m = which == i
        out.append(SurfelCloud(d["name"], d["category"], pts[m], nrm[m], rad[m], lab[m], tuple(d["label_names"])))
    return out


@dataclass(frozen=True)
class DerivedKind:
    """How one kind of derived data is recorded.

    Attributes:
        topic: its topic.
        encode: ``(obj, derived) -> (message or point-cloud columns, metadata dict[str, str])``; ``derived`` is
            the whole mapping given to the writer (e.g. clusters index the fused map). A dict of 1-D numpy
            columns (``x, y, z`` first) becomes a ``foxglove.PointCloud`` in frame ``world``; anything else must
            be a Foxglove protobuf message (e.g. ``foxglove.SceneUpdate`` for grasps and paths).
        decode: ``(columns or message, metadata) -> obj``.
        point_cloud: whether the kind is a point cloud (decode then gets the columns).
    """

    topic: str
    encode: Callable[[Any, Mapping[str, Any]], tuple[Any, dict[str, str]]]
    decode: Callable[[Any, Mapping[str, str]], Any]
    point_cloud: bool = True


DERIVED: dict[str, DerivedKind] = {
    "fused": DerivedKind("/map/fused", _encode_fused, _decode_fused),
    "clusters": DerivedKind("/map/clusters", _encode_clusters, _decode_clusters),
    "parts": DerivedKind("/segmentation/parts", _encode_parts, _decode_parts),
}


def register_derived(name: str, kind: DerivedKind) -> None:
    """Add a kind of derived data (e.g. ``"grasps"`` on ``/grasps`` as foxglove.SceneUpdate)."""
    if name in DERIVED or kind.topic in {k.topic for k in DERIVED.values()} | set(TOPICS.values()):
        raise ValueError(f"derived kind {name!r} or topic {kind.topic!r} already registered")
    DERIVED[name] = kind


def _encode_grasp(g: Mapping[str, Any], derived: Mapping[str, Any]):
    """``grasp``: ``{"pose": [4, 4] world <- hand, "boxes": [(world <- box [4, 4], size [3]), ...] (the fingers,
    the palm), "path": [N, 3] or None (the tool's path along the trajectory), "trajectory": [N, 6] or None}`` as a
    foxglove.SceneUpdate (an entity ``grasp`` in ``world``: the boxes as cubes, the path as a line strip); the pose
    and the trajectory are kept exactly in the ``bishtorch.derived.grasp`` metadata record."""
    from foxglove_schemas_protobuf.Color_pb2 import Color
    from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.Point3_pb2 import Point3
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

    pb = _pb()

    def pose(T):
        T = np.asarray(torch.as_tensor(T).detach().cpu().double(), np.float64)
        x, y, z, w = _mat_to_quat(T[:3, :3])
        return Pose(position=Vector3(x=T[0, 3], y=T[1, 3], z=T[2, 3]), orientation=Quaternion(x=x, y=y, z=z, w=w))

    T = np.asarray(torch.as_tensor(g["pose"]).detach().cpu().double(), np.float64).reshape(4, 4)
    cubes = [CubePrimitive(pose=pose(B), size=Vector3(x=float(s[0]), y=float(s[1]), z=float(s[2])),
                           color=Color(r=0.9, g=0.2, b=0.1, a=0.8)) for B, s in g.get("boxes", ())]
    lines = []
    path = g.get("path")
    if path is not None and len(path):
        pts = [Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in np.asarray(path, np.float64)]
        lines.append(LinePrimitive(type=LinePrimitive.LINE_STRIP, pose=pose(np.eye(4)), thickness=0.004,
                                   scale_invariant=False, points=pts, color=Color(r=0.1, g=0.4, b=0.9, a=1.0)))
    ent = SceneEntity(timestamp=_stamp(0), frame_id=WORLD, id="grasp", cubes=cubes, lines=lines)
    traj = g.get("trajectory")
    meta = {"pose": json.dumps(T.tolist()),
            "trajectory": json.dumps(None if traj is None else torch.as_tensor(traj).double().tolist())}
    return pb["SceneUpdate"](entities=[ent]), meta


def _decode_grasp(msg, meta) -> dict[str, Any]:
    traj = json.loads(meta.get("trajectory", "null"))
    if "pose" not in meta:
        raise ValueError("no 'pose' in the bishtorch.derived.grasp metadata")
    return {"pose": torch.tensor(json.loads(meta["pose"]), dtype=torch.float64),
            "trajectory": None if traj is None else torch.tensor(traj, dtype=torch.float64),
            "boxes": len(msg.entities[0].cubes) if msg.entities else 0}


# The chosen grasp (``bishtorch grasp``): the fingers / palm as cubes, the tool path as a line strip.
register_derived("grasp", DerivedKind("/grasp", _encode_grasp, _decode_grasp, point_cloud=False))


# ----------------------------------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------------------------------

def _derived_records(derived: Mapping[str, Any], ns: int) -> list[tuple[str, Any, str, dict[str, str]]]:
    """Encode derived data: ``[(topic, message, metadata record name, metadata)]`` (all encoded before any write)."""
    unknown = sorted(set(derived) - set(DERIVED))
    if unknown:
        raise ValueError(f"unknown derived data {unknown}; known: {sorted(DERIVED)}")
    out = []
    for name, obj in derived.items():
        if obj is None:
            continue
        kind = DERIVED[name]
        payload, meta = kind.encode(obj, derived)
        msg = _cloud_msg(ns, WORLD, payload) if kind.point_cloud else payload
        out.append((kind.topic, msg, f"bishtorch.derived.{name}", {k: str(v) for k, v in meta.items()}))
    return out


def _write_derived(writer, derived: Mapping[str, Any], ns: int) -> None:
    """Write derived data through an ``mcap_protobuf`` writer at time ``ns``."""
    for topic, msg, meta_name, meta in _derived_records(derived, ns):
        writer.write_message(topic, msg, log_time=int(ns), publish_time=int(ns))
        if meta:
            writer.add_metadata(meta_name, meta)


class RecordingWriter:
    """Streams a scan into an MCAP file, atomically: everything goes to a temporary file in the target's folder,
    renamed onto ``path`` by :meth:`close` (a failure or an exception inside ``with`` leaves nothing behind).

    Use :func:`write_recording` for a whole scan at once; this class is for writing frame by frame (e.g. from
    a robot) and for building special recordings in tests.

    Args:
        path: the ``.mcap`` file to write.
        cam: the camera of every frame.
        depth_encoding: ``"32FC1"`` (metres, exact) or ``"16UC1"`` (millimetres, rounded).
        base_pose: ``[4, 4]`` ``world <- base_link`` (default identity), written on ``/tf_static``.
        static: extra fixed transforms ``[(parent, child, T parent <- child)]`` for ``/tf_static``.
        camera_parent: parent frame of the per-frame camera transform on ``/tf``.
        metadata: extra file metadata (``str -> str``) in the ``bishtorch`` record.
    """

    def __init__(self, path: str | Path, cam: CameraCfg, depth_encoding: str = "32FC1",
                 base_pose: Tensor | np.ndarray | None = None,
                 static: Sequence[tuple[str, str, Any]] = (), camera_parent: str = BASE,
                 metadata: Mapping[str, str] | None = None):
        from mcap_protobuf.writer import Writer

        from bishtorch.provenance import versions

        if depth_encoding not in _DEPTH_ENCODINGS:
            raise ValueError(f"depth_encoding must be one of {_DEPTH_ENCODINGS}, got {depth_encoding!r}")
        self.path = Path(path)
        self.cam, self.depth_encoding, self.camera_parent = cam, depth_encoding, camera_parent
        self.base_pose = np.eye(4) if base_pose is None else np.asarray(torch.as_tensor(base_pose).cpu(), np.float64)
        self.static = [(p, c, np.asarray(torch.as_tensor(T).cpu(), np.float64)) for p, c, T in static]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self._tmp = tempfile.mkstemp(prefix=self.path.name + ".", suffix=".tmp", dir=self.path.parent)
        self._file = os.fdopen(fd, "wb")
        self._writer = Writer(self._file)
        self._last_ns: int | None = None
        self._static_written = False
        self._done = False
        meta = {"layout": LAYOUT_VERSION, "depth_encoding": depth_encoding, "camera": json.dumps(asdict(cam)),
                "versions": json.dumps(versions()), **(metadata or {})}
        self._writer.add_metadata("bishtorch", {k: str(v) for k, v in meta.items()})

    # low-level --------------------------------------------------------------------------------------------------
    def message(self, topic: str, msg, ns: int) -> None:
        """Write one protobuf message with ``log_time = publish_time = ns``."""
        self._writer.write_message(topic, msg, log_time=int(ns), publish_time=int(ns))

    def transforms(self, ns: int, edges: Sequence[tuple[str, str, Any]], static: bool = False) -> None:
        """One ``foxglove.FrameTransforms`` on ``/tf`` (or ``/tf_static``) with ``(parent, child, T)`` edges."""
        msg = _pb()["FrameTransforms"](transforms=[
            _transform_msg(ns, p, c, np.asarray(torch.as_tensor(T).cpu(), np.float64)) for p, c, T in edges])
        self.message(TOPICS["tf_static" if static else "tf"], msg, ns)

    def write_static(self, ns: int) -> None:
        self.transforms(ns, [(WORLD, BASE, self.base_pose), *self.static], static=True)
        self._static_written = True

    # frames -----------------------------------------------------------------------------------------------------
    def frame(self, ns: int, depth, pose, object_id=None, part_label=None, joints=None,
              joint_names: Sequence[str] | None = None) -> None:
        """Write one frame at capture time ``ns``.

        Args:
            ns: capture time [ns]; strictly increasing from frame to frame.
            depth: ``[H, W]`` z-depth [m] (``0`` = no return).
            pose: ``[4, 4]`` ``world <- camera_optical``; written on ``/tf`` as ``camera_parent <- camera_optical``
                (``base_link`` by default: ``inverse(base_pose) @ pose``). ``None``: no transform is written
                (the caller writes its own chain with :meth:`transforms`).
            object_id, part_label: optional ``[H, W]`` ground-truth images (``-1`` = none).
            joints: optional ``[J]`` joint positions [rad] for ``/joint_states``.
            joint_names: their names (default :data:`~bishtorch.robot.urdf.ARM_JOINTS`).
        """
        ns, cam = int(ns), self.cam
        d = np.asarray(torch.as_tensor(depth).detach().cpu(), np.float32)
        if d.shape != (cam.height, cam.width):
            raise ValueError(f"depth is {d.shape}, camera is {(cam.height, cam.width)}")
        if self._last_ns is not None and ns <= self._last_ns:
            raise ValueError(f"frame times must increase: {ns} after {self._last_ns}")
        if not self._static_written:
            self.write_static(ns)
        self._last_ns = ns
        self.message(TOPICS["calibration"], _calibration_msg(ns, cam, CAMERA), ns)
        if pose is not None:
            T = np.asarray(torch.as_tensor(pose).detach().cpu(), np.float64)
            if T.shape != (4, 4) or not np.isfinite(T).all():
                raise ValueError(f"pose must be a finite [4, 4], got shape {T.shape}")
            if self.camera_parent == BASE:
                T = _rigid_inverse(self.base_pose) @ T
            elif self.camera_parent != WORLD:
                raise ValueError("camera_parent must be base_link or world; for another chain pass pose=None and "
                                 "write the transforms with transforms()")
            self.transforms(ns, [(self.camera_parent, CAMERA, T)])
        if joints is not None:
            from bishtorch.robot.urdf import ARM_JOINTS

            q = np.asarray(torch.as_tensor(joints).detach().cpu(), np.float64).reshape(-1)
            names = tuple(ARM_JOINTS if joint_names is None else joint_names)
            if len(names) != len(q):
                raise ValueError(f"{len(q)} joint positions for {len(names)} names")
            pb = _pb()
            joints_pb = [pb["JointState"](name=n, position=float(v)) for n, v in zip(names, q, strict=True)]
            js = pb["JointStates"](timestamp=_stamp(ns), joints=joints_pb)
            self.message(TOPICS["joint_states"], js, ns)
        for key, img in (("object_id", object_id), ("part_label", part_label)):
            if img is not None:
                a = np.asarray(torch.as_tensor(img).detach().cpu())
                if a.shape != d.shape:
                    raise ValueError(f"{key} image is {a.shape}, depth is {d.shape}")
                self.message(TOPICS[key], _image_msg(ns, CAMERA, _encode_ids(a, key), "16UC1"), ns)
        self.message(TOPICS["depth"], _image_msg(ns, CAMERA, _encode_depth(d, self.depth_encoding),
                                                 self.depth_encoding), ns)

    def derived(self, derived: Mapping[str, Any], ns: int | None = None) -> None:
        """Write derived data (keys of :data:`DERIVED`: ``fused``, ``clusters``, ``parts``, ...) at time ``ns``
        (default: the last frame's)."""
        if ns is None:
            ns = 0 if self._last_ns is None else self._last_ns
        _write_derived(self._writer, derived, ns)

    # closing ----------------------------------------------------------------------------------------------------
    def close(self) -> Path:
        """Finish the file and move it onto ``path``."""
        if self._done:
            return self.path
        try:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self._done = True
        return self.path

    def abort(self) -> None:
        """Drop the temporary file (nothing is written to ``path``)."""
        self._done = True
        try:
            self._file.close()
        finally:
            Path(self._tmp).unlink(missing_ok=True)

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_recording(path: str | Path, frames: Frame | Sequence[Frame], poses: Tensor | None, cam: CameraCfg,
                    joint_states: Tensor | np.ndarray | None = None, times: Sequence[int] | Tensor | None = None,
                    derived: Mapping[str, Any] | None = None, *, depth_encoding: str = "32FC1",
                    ground_truth: bool = True, base_pose: Tensor | np.ndarray | None = None,
                    joint_names: Sequence[str] | None = None, metadata: Mapping[str, str] | None = None) -> Path:
    """Write a scan as an MCAP recording (layout: module docstring), atomically.

    Args:
        path: the ``.mcap`` file.
        frames: a batched :class:`Frame` ``[F, H, W]`` or a list of frames.
        poses: ``[F, 4, 4]`` ``world <- camera_optical``; ``None`` = the frames' own ``pose``.
        cam: the camera.
        joint_states: optional ``[F, J]`` joint positions [rad] per frame (names: ``joint_names``, default
            :data:`~bishtorch.robot.urdf.ARM_JOINTS`).
        times: ``[F]`` capture times [ns], strictly increasing; default ``1 s + i * 100 ms``.
        derived: optional derived data by kind (:data:`DERIVED`): ``fused`` (:class:`SurfelMap`), ``clusters``
            (a :class:`~bishtorch.scene.clusters.Segmentation` of ``fused``), ``parts`` (list of segmented
            :class:`SurfelCloud`); recorded at the last frame's time.
        depth_encoding: ``"32FC1"`` metres (exact, default) or ``"16UC1"`` millimetres (rounded).
        ground_truth: write the frames' ``object_id`` / ``part_label`` images (simulated scans).
        base_pose: ``[4, 4]`` ``world <- base_link`` (default identity).
        joint_names: names of the ``joint_states`` columns.
        metadata: extra file metadata.

    Returns:
        ``path``.
    """
    from bishtorch.scene.fusion import stack_frames

    fr = stack_frames(frames, cam)
    F = len(fr)
    P = fr.pose if poses is None else torch.as_tensor(poses)
    P = P.detach().cpu().to(torch.float64).reshape(-1, 4, 4)
    if P.shape[0] != F:
        raise ValueError(f"{P.shape[0]} poses for {F} frames")
    t = [1_000_000_000 + i * 100_000_000 for i in range(F)] if times is None else [int(x) for x in
                                                                                    torch.as_tensor(times).tolist()]
    if len(t) != F:
        raise ValueError(f"{len(t)} times for {F} frames")
    q = None
    if joint_states is not None:
        q = torch.as_tensor(joint_states).detach().cpu().to(torch.float64)
        if q.dim() != 2 or q.shape[0] != F:
            raise ValueError(f"joint_states must be [F={F}, J], got {tuple(q.shape)}")
    with RecordingWriter(path, cam, depth_encoding, base_pose=base_pose, metadata=metadata) as w:
        for i in range(F):
            w.frame(t[i], fr.depth[i], P[i],
                    object_id=fr.object_id[i] if ground_truth else None,
                    part_label=fr.part_label[i] if ground_truth else None,
                    joints=None if q is None else q[i], joint_names=joint_names)
        if derived:
            w.derived(derived)
    return Path(path)


def append_derived(src: str | Path, dst: str | Path, derived: Mapping[str, Any], ns: int | None = None,
                   metadata: Mapping[str, str] | None = None) -> Path:
    """A copy of recording ``src`` with derived data added, written atomically to ``dst`` (may be ``src``).

    Every schema, channel, message (file order, bytes unchanged) and metadata record of ``src`` is copied, except
    the topics and ``bishtorch.derived.<name>`` records of the derived kinds given (they are replaced); then the
    derived data (keys of :data:`DERIVED`, as for :func:`write_recording`) is written at ``ns`` (default: the
    last frame's time). ``metadata`` entries are added to the ``bishtorch`` record.

    Raises:
        RecordingError: ``src`` is not a readable recording (:func:`read_recording`).
        ValueError: unknown derived kinds or data that cannot be encoded (nothing is written).
    """
    from mcap_protobuf.writer import Writer

    src, dst = Path(src), Path(dst)
    rec = read_recording(src)
    ns = int(rec.times[-1]) if ns is None else int(ns)
    records = _derived_records(derived, ns)
    schemas, channels, messages, meta_records = _read_records(src)
    drop_topics = {DERIVED[k].topic for k, v in derived.items() if v is not None}
    drop_meta = {f"bishtorch.derived.{k}" for k, v in derived.items() if v is not None}
    if metadata:
        meta_records = dict(meta_records)
        meta_records["bishtorch"] = {**meta_records.get("bishtorch", {}), **{k: str(v) for k, v in metadata.items()}}
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=dst.name + ".", suffix=".tmp", dir=dst.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            w = Writer(f)
            raw = w._writer  # the underlying mcap.writer.Writer: raw copies of the source's records
            schema_ids, channel_ids = {}, {}
            for m in messages:
                ch = channels[m.channel_id]
                if ch.topic in drop_topics:
                    continue
                if ch.id not in channel_ids:
                    sid = 0
                    if ch.schema_id in schemas:
                        sc = schemas[ch.schema_id]
                        if sc.id not in schema_ids:
                            schema_ids[sc.id] = raw.register_schema(sc.name, sc.encoding, sc.data)
                        sid = schema_ids[sc.id]
                    channel_ids[ch.id] = raw.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
                raw.add_message(channel_ids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
            for name, md in meta_records.items():
                if name not in drop_meta:
                    w.add_metadata(name, dict(md))
            for topic, msg, meta_name, meta in records:
                w.write_message(topic, msg, log_time=ns, publish_time=ns)
                if meta:
                    w.add_metadata(meta_name, meta)
            w.finish()
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, dst)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return dst


# ----------------------------------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------------------------------

@dataclass
class Recording:
    """A scan read from an MCAP recording.

    Attributes:
        path: the file.
        frames: batched :class:`Frame` ``[F, H, W]``: ``depth`` float32 [m]; ``object_id`` / ``part_label`` int64
            from the ground-truth images (``-1`` everywhere when the recording has none); ``normal`` zeros (not
            recorded); ``pose`` = :attr:`poses`.
        poses: ``[F, 4, 4]`` float64 ``world <- camera_optical``.
        cam: the camera (intrinsics from ``/camera/calibration``, ranges from the metadata).
        times: ``[F]`` int64 capture times [ns].
        joint_names: names on ``/joint_states`` (empty without joint states).
        joint_positions: ``[J, n]`` float64 [rad], one row per ``/joint_states`` message.
        joint_times: ``[J]`` int64 [ns].
        has_ground_truth: whether ``object_id`` / ``part_label`` came from the file.
        camera_frame: the depth images' ``frame_id``.
        derived: derived data by kind (``fused``: :class:`SurfelMap`, ``clusters``: ``{"cluster_of", "plane"}``,
            ``parts``: list of :class:`SurfelCloud`).
        metadata: the file's metadata records (name -> dict).
    """

    path: Path
    frames: Frame
    poses: Tensor
    cam: CameraCfg
    times: Tensor
    joint_names: tuple[str, ...] = ()
    joint_positions: Tensor = field(default_factory=lambda: torch.zeros(0, 0, dtype=torch.float64))
    joint_times: Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.int64))
    has_ground_truth: bool = False
    camera_frame: str = CAMERA
    derived: dict[str, Any] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.times.shape[0])


def recording_to_scan(recording: Recording, joint_tolerance_ns: int = 0):
    """The scene pipeline's input from a recording: ``(scan, cam)``, what
    :func:`~bishtorch.scene.pipeline.fuse_scan` takes (``fuse_scan(scan, cam, ...)``).

    Args:
        recording: from :func:`read_recording`.
        joint_tolerance_ns: a ``/joint_states`` message serves a frame when their timestamps differ by at most
            this (the nearest is taken); ``0`` = exact match, as written by :func:`write_recording`.

    Returns:
        ``(scan, cam)``: a :class:`bishtorch.scene.pipeline.Scan` and the recording's :class:`CameraCfg`. In the
        scan, ``frames`` is ``recording.frames`` (poses inside, ``world <- camera_optical``); ``q`` is ``[F, 6]``
        float64 [rad], the ``joint_1 .. joint_6`` columns of ``/joint_states`` at each frame's time (all of the
        recorded columns, in their order, when the names differ), **NaN** for a frame without joint states (every
        row NaN for a recording without ``/joint_states``); ``times`` is ``[F]`` float64 [s] from the scan's start:
        the ``scan_start_ns`` entry of the ``bishtorch`` metadata record when present (simulated scans:
        ``times`` then equals the simulated capture times), else the first frame's time (``times[0] = 0``);
        ``seed`` and ``noisy`` come from the metadata entries ``noise_seed`` / ``noisy`` when present, else
        ``0`` / ``True`` (a real sensor is noisy).
    """
    from bishtorch.robot.urdf import ARM_JOINTS
    from bishtorch.scene.pipeline import Scan

    F = len(recording)
    names = tuple(recording.joint_names)
    if names and set(ARM_JOINTS) <= set(names):
        cols = [names.index(j) for j in ARM_JOINTS]
    else:
        cols = list(range(len(names))) if names else list(range(len(ARM_JOINTS)))
    q = torch.full((F, len(cols)), float("nan"), dtype=torch.float64)
    jt, jp = recording.joint_times, recording.joint_positions
    if names and jt.numel():
        order = torch.argsort(jt, stable=True)
        jt, jp = jt[order], jp[order][:, cols]
        t = recording.times
        j = torch.searchsorted(jt, t).clamp(max=len(jt) - 1)
        jm = (j - 1).clamp(min=0)
        best = torch.where((jt[jm] - t).abs() <= (jt[j] - t).abs(), jm, j)
        ok = (jt[best] - t).abs() <= int(joint_tolerance_ns)
        q[ok] = jp[best[ok]]
    meta = recording.metadata.get("bishtorch", {})
    start = int(meta["scan_start_ns"]) if "scan_start_ns" in meta else int(recording.times[0])
    times = (recording.times - start).to(torch.float64) * 1e-9
    noisy = str(meta.get("noisy", "true")).lower() not in ("false", "0", "no")
    scan = Scan(recording.frames, q, times, int(meta.get("noise_seed", 0)), noisy)
    return scan, recording.cam


def _read_records(path: Path):
    """All schemas, channels, messages (file order) and metadata of ``path``; truncation / corruption raise."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, messages, metadata = {}, {}, [], {}
    footer = False
    try:
        with open(path, "rb") as f:
            for rec in StreamReader(f, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    messages.append(rec)
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Footer):
                    footer = True
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except Exception as e:  # McapError, zstd / lz4 / protobuf / struct errors
        size = path.stat().st_size
        if size == 0:
            raise RecordingError(f"{path}: empty file, not an MCAP recording") from None
        if isinstance(e, EndOfFile | struct.error):
            raise RecordingError(f"{path}: truncated: the file ({size} bytes) ends before the MCAP footer") from None
        raise RecordingError(f"{path}: corrupt MCAP recording ({type(e).__name__}: {e})") from None
    if not footer:
        raise RecordingError(f"{path}: truncated (no MCAP footer)")
    return schemas, channels, messages, metadata


def _decoder(path: Path, topic: str, channel, schema, allowed: Sequence[str]):
    pb = _pb()
    if schema is None or schema.name not in allowed:
        got = None if schema is None else schema.name
        raise RecordingError(f"{path}: topic {topic} has schema {got!r}, expected one of {list(allowed)}")
    if channel.message_encoding != "protobuf":
        raise RecordingError(f"{path}: topic {topic} is {channel.message_encoding!r}-encoded; only protobuf "
                             "(Foxglove schemas) is supported")
    cls = pb.get(schema.name.split(".", 1)[-1]) if schema.name.startswith("foxglove.") else None
    if cls is None:  # another protobuf schema (e.g. of a registered derived kind): from the file's descriptors
        from mcap_protobuf.decoder import DecoderFactory

        try:
            parse = DecoderFactory().decoder_for(channel.message_encoding, schema)
        except Exception as e:
            raise RecordingError(f"{path}: topic {topic}: unusable protobuf schema {schema.name!r}: {e}") from None
    else:
        parse = cls.FromString

    def decode(data: bytes):
        try:
            return parse(data)
        except Exception as e:  # google.protobuf.message.DecodeError
            raise RecordingError(f"{path}: corrupt {schema.name} message on {topic}: {e}") from None

    return decode


def _image_array(path: Path, msg, topic: str, i: int) -> np.ndarray:
    H, W, enc, step = int(msg.height), int(msg.width), msg.encoding, int(msg.step)
    dt = {"32FC1": np.dtype("<f4"), "16UC1": np.dtype("<u2"), "mono16": np.dtype("<u2")}.get(enc)
    if dt is None:
        raise RecordingError(f"{path}: {topic} frame {i} has encoding {enc!r}; supported: 32FC1, 16UC1, mono16")
    if step < W * dt.itemsize or len(msg.data) < step * H:
        raise RecordingError(f"{path}: {topic} frame {i}: {len(msg.data)} bytes do not hold {H} x {W} {enc} "
                             f"rows of step {step}")
    rows = np.frombuffer(msg.data, np.uint8, count=step * H).reshape(H, step)[:, :W * dt.itemsize]
    return np.ascontiguousarray(rows).view(dt).astype(dt.newbyteorder("="))


def _camera_from_calibration(path: Path, cal, meta_cam: dict) -> CameraCfg:
    K = list(cal.K)
    if len(K) != 9 or K[0] == 0:
        raise RecordingError(f"{path}: /camera/calibration has no valid K ({K})")
    if any(abs(float(d)) > 0 for d in cal.D):
        warnings.warn(f"{path}: the calibration has distortion {list(cal.D)}; it is ignored (pinhole assumed)",
                      stacklevel=3)
    kw = {k: meta_cam[k] for k in ("min_range", "max_range", "baseline") if k in meta_cam}
    try:
        return CameraCfg(width=int(cal.width), height=int(cal.height), fx=float(K[0]), fy=float(K[4]),
                         cx=float(K[2]) + 0.5, cy=float(K[5]) + 0.5, **kw)
    except ValueError as e:
        raise RecordingError(f"{path}: invalid calibration: {e}") from None


def read_recording(path: str | Path, pose_tolerance_ns: int = 0, world_frame: str = WORLD) -> Recording:
    """Read and validate a scan recording (layout: module docstring).

    Args:
        path: the ``.mcap`` file.
        pose_tolerance_ns: a ``/tf`` transform serves a depth frame when their timestamps differ by at most this
            (the nearest is taken); ``0`` = exact match, as written by :func:`write_recording`.
        world_frame: root of the transform tree.

    Returns:
        The :class:`Recording`; frames in capture order.

    Raises:
        RecordingError: the file is missing, truncated or corrupt; a required topic (``/camera/depth``,
            ``/camera/calibration``, ``/tf``) is missing or has another schema; a frame has no pose (no chain
            to ``world_frame``, or no ``/tf`` transform at its time); poses or frames out of order; a
            calibration that disagrees with the image size or changes during the recording; ground-truth
            images missing for some frames.
    """
    path = Path(path)
    schemas, channels, messages, metadata = _read_records(path)
    by_topic: dict[str, list] = {}
    chan_of_topic = {}
    for m in messages:
        ch = channels.get(m.channel_id)
        if ch is None:
            raise RecordingError(f"{path}: corrupt, a message refers to unknown channel {m.channel_id}")
        chan_of_topic.setdefault(ch.topic, ch)
        by_topic.setdefault(ch.topic, []).append(m)
    for msgs in by_topic.values():
        msgs.sort(key=lambda m: m.log_time)  # stable: file order among equal log times
    missing = [f"{TOPICS[k]} ({_SCHEMA_OF[k][0]})" for k in REQUIRED if TOPICS[k] not in by_topic]
    if missing:
        raise RecordingError(f"{path}: missing topics: {', '.join(missing)}; present: {sorted(by_topic)}")

    def decoded(key: str) -> list[tuple[int, Any]]:
        topic = TOPICS[key]
        if topic not in by_topic:
            return []
        ch = chan_of_topic[topic]
        dec = _decoder(path, topic, ch, schemas.get(ch.schema_id), _SCHEMA_OF[key])
        return [(m.log_time, dec(m.data)) for m in by_topic[topic]]

    meta = metadata.get("bishtorch", {})
    meta_cam = json.loads(meta["camera"]) if "camera" in meta else {}

    # Depth frames, in capture order.
    depth_msgs = decoded("depth")
    times = [_ns(m.timestamp) if m.HasField("timestamp") else lt for lt, m in depth_msgs]
    for i in range(1, len(times)):
        if times[i] <= times[i - 1]:
            raise RecordingError(f"{path}: depth frames out of order: frame {i} has timestamp {times[i]} ns, "
                                 f"frame {i - 1} {times[i - 1]} ns")
    frame_ids = {m.frame_id for _, m in depth_msgs}
    if len(frame_ids) != 1:
        raise RecordingError(f"{path}: depth frames in several frames {sorted(frame_ids)}")
    camera_frame = frame_ids.pop() or CAMERA

    # Calibration: one camera for the whole recording, matching every image.
    cals = decoded("calibration")
    keys = {(int(c.width), int(c.height), tuple(c.K)) for _, c in cals}
    if len(keys) != 1:
        raise RecordingError(f"{path}: the calibration changes during the recording ({len(keys)} different ones)")
    cam = _camera_from_calibration(path, cals[0][1], meta_cam)
    depth = []
    for i, (_, m) in enumerate(depth_msgs):
        if (int(m.width), int(m.height)) != (cam.width, cam.height):
            raise RecordingError(f"{path}: calibration is {cam.width} x {cam.height} px but depth frame {i} "
                                 f"(t={times[i]} ns) is {m.width} x {m.height}")
        a = _image_array(path, m, TOPICS["depth"], i)
        d = a.astype(np.float32) / 1000.0 if m.encoding in ("16UC1", "mono16") else a.astype(np.float32)
        depth.append(np.where(np.isfinite(d), d, 0.0).astype(np.float32))
    depth_t = torch.from_numpy(np.stack(depth))

    # Transforms: static edges (valid always) and per-edge time series from /tf.
    static: dict[str, tuple[str, np.ndarray]] = {}
    dynamic: dict[str, tuple[str, list[int], list[np.ndarray]]] = {}

    def edges(msg):
        return list(msg.transforms) if hasattr(msg, "transforms") else [msg]

    for _, msg in decoded("tf_static"):
        for tf in edges(msg):
            static[tf.child_frame_id] = (tf.parent_frame_id, _transform_matrix(tf))
    for k, (lt, msg) in enumerate(decoded("tf")):
        for tf in edges(msg):
            child, parent = tf.child_frame_id, tf.parent_frame_id
            t = _ns(tf.timestamp) if tf.HasField("timestamp") else lt
            par, ts, Ts = dynamic.setdefault(child, (parent, [], []))
            if par != parent:
                raise RecordingError(f"{path}: /tf gives frame {child!r} two parents, {par!r} and {parent!r}")
            if ts and t <= ts[-1]:
                raise RecordingError(f"{path}: poses out of order on /tf: {parent} -> {child} in message {k} has "
                                     f"timestamp {t} ns, not after the previous one ({ts[-1]} ns)")
            ts.append(t)
            Ts.append(_transform_matrix(tf))
    both = sorted(set(static) & set(dynamic))
    if both:
        raise RecordingError(f"{path}: frames {both} are both on /tf_static and /tf")

    chain = []  # (child, parent) from the camera up to the world
    node, seen = camera_frame, set()
    while node != world_frame:
        if node in seen:
            raise RecordingError(f"{path}: the transform tree has a cycle through {node!r}")
        seen.add(node)
        if node in static:
            chain.append((node, static[node][0]))
            node = static[node][0]
        elif node in dynamic:
            chain.append((node, dynamic[node][0]))
            node = dynamic[node][0]
        else:
            have = sorted(f"{p} -> {c}" for c, (p, *_) in {**static, **dynamic}.items())
            raise RecordingError(f"{path}: no pose for the frames: no transform chain from {world_frame!r} to "
                                 f"{camera_frame!r} (stops at {node!r}; transforms: {have})")
    poses = np.empty((len(times), 4, 4))
    for i, t in enumerate(times):
        T = np.eye(4)
        for child, parent in chain:  # T = parent <- ... <- camera, built camera-side first
            if child in static:
                E = static[child][1]
            else:
                _, ts, Ts = dynamic[child]
                j = int(np.searchsorted(ts, t))
                cand = [c for c in (j - 1, j) if 0 <= c < len(ts)]
                best = min(cand, key=lambda c: abs(ts[c] - t)) if cand else None
                if best is None or abs(ts[best] - t) > pose_tolerance_ns:
                    raise RecordingError(f"{path}: frame {i} (t={t} ns) has no pose: no /tf transform "
                                         f"{parent} -> {child} at that time (tolerance {pose_tolerance_ns} ns)")
                E = Ts[best]
            T = E @ T
        poses[i] = T

    # Ground-truth images (optional, all frames or none).
    F, H, W = depth_t.shape
    gt = {}
    for key in ("object_id", "part_label"):
        msgs = decoded(key)
        if not msgs:
            continue
        at = {(_ns(m.timestamp) if m.HasField("timestamp") else lt): m for lt, m in msgs}
        imgs = []
        for i, t in enumerate(times):
            if t not in at:
                raise RecordingError(f"{path}: {TOPICS[key]} has no image for frame {i} (t={t} ns)")
            m = at[t]
            if (int(m.width), int(m.height)) != (W, H):
                raise RecordingError(f"{path}: {TOPICS[key]} frame {i} is {m.width} x {m.height}, depth {W} x {H}")
            imgs.append(_image_array(path, m, TOPICS[key], i).astype(np.int64) - 1)
        gt[key] = torch.from_numpy(np.stack(imgs))
    none = torch.full((F, H, W), NO_RETURN, dtype=torch.int64)
    pose_t = torch.from_numpy(poses)
    frames = Frame(depth_t, gt.get("object_id", none), gt.get("part_label", none.clone()),
                   torch.zeros(F, H, W, 3), pose_t)

    # Joint states (optional).
    js = decoded("joint_states")
    names: tuple[str, ...] = ()
    q, qt = [], []
    for k, (lt, m) in enumerate(js):
        n = tuple(j.name for j in m.joints)
        if k == 0:
            names = n
        elif n != names:
            raise RecordingError(f"{path}: /joint_states message {k} has joints {n}, the first one {names}")
        q.append([j.position for j in m.joints])
        qt.append(_ns(m.timestamp) if m.HasField("timestamp") else lt)
    joint_positions = torch.tensor(q, dtype=torch.float64).reshape(len(q), len(names))
    joint_times = torch.tensor(qt, dtype=torch.int64)

    # Derived data (optional).
    derived = {}
    for name, kind in DERIVED.items():
        if kind.topic not in by_topic:
            continue
        ch = chan_of_topic[kind.topic]
        schema = schemas.get(ch.schema_id)
        allowed = ("foxglove.PointCloud",) if kind.point_cloud else ((schema.name,) if schema else ())
        msg = _decoder(path, kind.topic, ch, schema, allowed)(by_topic[kind.topic][-1].data)
        try:
            payload = _cloud_columns(msg) if kind.point_cloud else msg
            derived[name] = kind.decode(payload, metadata.get(f"bishtorch.derived.{name}", {}))
        except ValueError as e:
            raise RecordingError(f"{path}: {kind.topic}: {e}") from None

    return Recording(path=path, frames=frames, poses=pose_t, cam=cam, times=torch.tensor(times, dtype=torch.int64),
                     joint_names=names, joint_positions=joint_positions, joint_times=joint_times,
                     has_ground_truth=bool(gt), camera_frame=camera_frame, derived=derived, metadata=metadata)
