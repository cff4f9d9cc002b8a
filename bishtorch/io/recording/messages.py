"""Foxglove protobuf messages of a recording and small conversions (transforms, images, point clouds); the
layout's topics and constants (the layout: :mod:`bishtorch.io.recording`)."""

import math
from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from bishtorch.errors import FileFormatError
from bishtorch.sensor.camera import CameraCfg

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


class RecordingError(FileFormatError):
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

