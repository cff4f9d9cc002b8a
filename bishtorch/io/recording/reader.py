"""Reading a recording back: :func:`read_recording` (validated; poses composed along ``/tf``) and
:func:`recording_to_scan`, the scene pipeline's input."""

import json
import struct
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from bishtorch.io.recording.derived import (
    DERIVED,
)
from bishtorch.io.recording.messages import (
    _SCHEMA_OF,
    CAMERA,
    REQUIRED,
    TOPICS,
    WORLD,
    RecordingError,
    _cloud_columns,
    _ns,
    _pb,
    _transform_matrix,
)
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import NO_RETURN, Frame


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
    :func:`~bishtorch.perception.stages.fuse_scan` takes (``fuse_scan(scan, cam, ...)``).

    Args:
        recording: from :func:`read_recording`.
        joint_tolerance_ns: a ``/joint_states`` message serves a frame when their timestamps differ by at most
            this (the nearest is taken); ``0`` = exact match, as written by :func:`write_recording`.

    Returns:
        ``(scan, cam)``: a :class:`bishtorch.sensor.frames.Scan` and the recording's :class:`CameraCfg`. In the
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
    from bishtorch.sensor.frames import Scan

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


MAX_ROW_PADDING = 64   # bytes an image row may be padded by (alignment); more means another encoding than announced


def _image_array(path: Path, msg, topic: str, i: int) -> np.ndarray:
    H, W, enc, step = int(msg.height), int(msg.width), msg.encoding, int(msg.step)
    dt = {"32FC1": np.dtype("<f4"), "16UC1": np.dtype("<u2"), "mono16": np.dtype("<u2")}.get(enc)
    if dt is None:
        raise RecordingError(f"{path}: {topic} frame {i} has encoding {enc!r}; supported: 32FC1, 16UC1, mono16")
    row = W * dt.itemsize
    if not row <= step < row + MAX_ROW_PADDING or len(msg.data) != step * H:
        raise RecordingError(f"{path}: {topic} frame {i}: {len(msg.data)} bytes in rows of step {step} are not "
                             f"{H} x {W} {enc} pixels ({row * H} bytes, rows padded by less than "
                             f"{MAX_ROW_PADDING}): another encoding than the one announced?")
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
        depth.append(np.where(np.isfinite(d) & (d > 0), d, 0.0).astype(np.float32))   # NaN, inf, <= 0: no return
    depth_t = torch.from_numpy(np.stack(depth))

    # Transforms: static edges (valid always) and per-edge time series from /tf.
    static: dict[str, tuple[str, np.ndarray]] = {}
    dynamic: dict[str, tuple[str, list[int], list[np.ndarray]]] = {}

    def edges(msg):
        return list(msg.transforms) if hasattr(msg, "transforms") else [msg]

    def matrix(tf, key: str, k: int) -> np.ndarray:
        try:
            return _transform_matrix(tf)
        except ValueError as e:                                  # a zero or non-finite quaternion
            raise RecordingError(f"{path}: {TOPICS[key]} message {k}, frame {tf.child_frame_id!r} (parent "
                                 f"{tf.parent_frame_id!r}): {e}") from None

    for k, (_, msg) in enumerate(decoded("tf_static")):
        for tf in edges(msg):
            static[tf.child_frame_id] = (tf.parent_frame_id, matrix(tf, "tf_static", k))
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
            Ts.append(matrix(tf, "tf", k))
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
