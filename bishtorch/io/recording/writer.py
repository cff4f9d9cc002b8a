"""Writing a recording: :class:`RecordingWriter`, :func:`write_recording` and :func:`append_derived` (atomic: a
temporary file, renamed into place)."""

import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from bishtorch.io.recording.derived import (
    DERIVED,
    _derived_records,
    _write_derived,
)
from bishtorch.io.recording.messages import (
    _DEPTH_ENCODINGS,
    BASE,
    CAMERA,
    LAYOUT_VERSION,
    TOPICS,
    WORLD,
    _calibration_msg,
    _encode_depth,
    _encode_ids,
    _image_msg,
    _pb,
    _rigid_inverse,
    _stamp,
    _transform_msg,
)
from bishtorch.io.recording.reader import _read_records, read_recording
from bishtorch.provenance import atomic_path
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import Frame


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
            (a :class:`~bishtorch.perception.clusters.Segmentation` of ``fused``), ``parts`` (list of segmented
            :class:`SurfelCloud`); recorded at the last frame's time.
        depth_encoding: ``"32FC1"`` metres (exact, default) or ``"16UC1"`` millimetres (rounded).
        ground_truth: write the frames' ``object_id`` / ``part_label`` images (simulated scans).
        base_pose: ``[4, 4]`` ``world <- base_link`` (default identity).
        joint_names: names of the ``joint_states`` columns.
        metadata: extra file metadata.

    Returns:
        ``path``.
    """
    from bishtorch.sensor.frames import stack_frames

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
    with atomic_path(dst) as tmp, open(tmp, "wb") as f:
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
    return dst
