"""Derived data in a recording (``/map/fused``, ``/map/clusters``, ``/segmentation/parts``, ``/grasp``): encoding,
decoding, and :func:`register_derived` for new kinds."""

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from bishtorch.io.recording.messages import (
    TOPICS,
    WORLD,
    _cloud_msg,
    _int32,
    _mat_to_quat,
    _need,
    _pb,
    _stack3,
    _stamp,
    _surfel_columns,
)
from bishtorch.sensor.frames import SurfelMap
from bishtorch.structures import SurfelCloud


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
    """``seg``: a :class:`~bishtorch.perception.clusters.Segmentation` (or a ``[N]`` cluster index), rows of
    ``fused``."""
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

