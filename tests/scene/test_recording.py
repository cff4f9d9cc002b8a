"""MCAP recordings: round trips (rendered scan, 16UC1, no ground truth, derived data, robot-style TF chain),
atomic writes, and a clear RecordingError for every bad input (truncated, corrupt, missing topics, frames
without a pose, poses out of order, calibration mismatch)."""

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from bishtorch.io import recording as rec
from bishtorch.io.recording import RecordingError, RecordingWriter, read_recording, recording_to_scan, write_recording
from bishtorch.perception.fusion import FusionCfg, fuse_frames
from bishtorch.perception.stages import fuse_scan
from bishtorch.robot.urdf import ARM_JOINTS
from bishtorch.scene.depth import render_depth
from bishtorch.sensor.camera import CameraCfg
from bishtorch.sensor.frames import Frame, Scan, SurfelMap
from bishtorch.structures import SurfelCloud
from tests.scene.boxes import box_scene, ring_poses

CAM = CameraCfg(width=64, height=48, fx=52.0, fy=53.0, cx=32.0, cy=24.0, min_range=0.3, max_range=2.0)
TIMES = [1_700_000_000_000_000_000 + i * 33_333_333 for i in range(4)]


@pytest.fixture(scope="module")
def scan() -> Frame:
    """Four rendered 64 x 48 frames of a box on a table (ground-truth ids and labels included)."""
    scene = box_scene(((0.0, 0.0, 0.12, 0.08, 0.1), (0.2, 0.1, 0.06, 0.06, 0.15)))
    return render_depth(scene, CAM, ring_poses(4, radius=0.8))


@pytest.fixture(scope="module")
def good(scan, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "scan.mcap"
    q = torch.linspace(-1, 1, 24, dtype=torch.float64).reshape(4, 6)
    write_recording(path, scan, None, CAM, joint_states=q, times=TIMES)
    return path


def _rewrite(src: Path, dst: Path, keep=lambda topic, i, msg: True, edit=lambda topic, i, msg: msg.data) -> Path:
    """Copy ``src`` message by message (file order) into ``dst``: drop where ``keep`` is False, replace the data
    with ``edit``'s; ``i`` counts the messages of each topic."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start()
        schema_ids, channel_ids, count = {}, {}, {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.id not in channel_ids:
                if schema.id not in schema_ids:
                    schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                channel_ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                             schema_ids[schema.id])
            i = count[channel.topic] = count.get(channel.topic, -1) + 1
            if keep(channel.topic, i, msg):
                w.add_message(channel_ids[channel.id], msg.log_time, edit(channel.topic, i, msg), msg.publish_time)
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        w.finish()
    return dst


# --------------------------------------------------------------------------------------------------------- round trips

def test_round_trip_rendered_scan(scan, good):
    assert bool((scan.depth > 0).any()) and bool((scan.object_id >= 1).any())
    r = read_recording(good)
    assert len(r) == 4 and r.cam == CAM and r.has_ground_truth and r.camera_frame == "camera_optical"
    assert r.times.tolist() == TIMES
    assert r.frames.depth.dtype == torch.float32 and torch.equal(r.frames.depth, scan.depth)  # 32FC1: exact
    assert torch.equal(r.frames.object_id, scan.object_id) and torch.equal(r.frames.part_label, scan.part_label)
    assert r.poses.dtype == torch.float64 and r.poses.shape == (4, 4, 4)
    torch.testing.assert_close(r.poses, scan.pose, atol=1e-12, rtol=0)
    assert torch.equal(r.frames.pose, r.poses)
    assert r.joint_names == ARM_JOINTS and r.joint_times.tolist() == TIMES
    torch.testing.assert_close(r.joint_positions, torch.linspace(-1, 1, 24, dtype=torch.float64).reshape(4, 6),
                               atol=0, rtol=0)
    assert r.metadata["bishtorch"]["layout"] == rec.LAYOUT_VERSION
    scan_back, cam = recording_to_scan(r)
    assert isinstance(scan_back, Scan) and cam == CAM and len(scan_back) == 4
    assert scan_back.frames is r.frames and torch.equal(scan_back.poses, r.poses)
    assert scan_back.q.dtype == torch.float64 and torch.equal(scan_back.q, r.joint_positions)
    torch.testing.assert_close(scan_back.times, torch.tensor([(t - TIMES[0]) * 1e-9 for t in TIMES],
                                                             dtype=torch.float64))
    assert scan_back.noisy and scan_back.seed == 0


def test_recording_to_scan_joint_states_and_times(scan, tmp_path):
    """q: NaN without /joint_states or for frames without one, columns by name; times from ``scan_start_ns``."""
    path = write_recording(tmp_path / "noq.mcap", scan, None, CAM, times=TIMES,
                           metadata={"scan_start_ns": str(TIMES[0] - 500_000_000), "noisy": "false",
                                     "noise_seed": "7"})
    s, _ = recording_to_scan(read_recording(path))
    assert s.q.shape == (4, 6) and bool(s.q.isnan().all())
    torch.testing.assert_close(s.times, torch.tensor([0.5 + (t - TIMES[0]) * 1e-9 for t in TIMES],
                                                     dtype=torch.float64))
    assert not s.noisy and s.seed == 7
    q = torch.arange(24, dtype=torch.float64).reshape(4, 6)
    path = tmp_path / "q.mcap"
    with RecordingWriter(path, CAM) as w:                      # joints in reverse order, none at frame 2
        for i, t in enumerate(TIMES):
            if i != 2:
                w.frame(t, scan.depth[i], scan.pose[i], joints=q[i].flip(0), joint_names=ARM_JOINTS[::-1])
            else:
                w.frame(t, scan.depth[i], scan.pose[i])
    s, _ = recording_to_scan(read_recording(path))
    assert torch.equal(s.q[[0, 1, 3]], q[[0, 1, 3]]) and bool(s.q[2].isnan().all())
    s, _ = recording_to_scan(read_recording(path), joint_tolerance_ns=40_000_000)   # frame 2 takes a neighbour's
    assert not bool(s.q.isnan().any()) and torch.equal(s.q[[0, 1, 3]], q[[0, 1, 3]])
    fused = fuse_scan(s, CAM, FusionCfg(voxel_size=0.02, bounds=((-0.3, -0.3, -0.05), (0.3, 0.3, 0.3))))
    assert len(fused) > 50


def test_append_derived_copies_the_recording(good, tmp_path):
    from mcap.reader import make_reader

    g = torch.Generator().manual_seed(1)
    n = 50
    fused = SurfelMap(torch.rand(n, 3, generator=g), torch.nn.functional.normalize(torch.randn(n, 3, generator=g)),
                      torch.rand(n, generator=g) * 0.01, torch.zeros(n, dtype=torch.long),
                      torch.full((n,), -1, dtype=torch.long))
    out = rec.append_derived(good, tmp_path / "d.mcap", {"fused": fused}, metadata={"note": "x"})
    again = rec.append_derived(out, out, {"fused": fused.select(torch.arange(10))})   # in place: replaced
    assert again == out and sorted(p.name for p in tmp_path.iterdir()) == ["d.mcap"]

    def messages(path):
        with open(path, "rb") as f:
            return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]

    src, dst = messages(good), messages(out)
    assert [m for m in dst if m[0] != "/map/fused"] == src            # the recording itself, byte for byte
    assert [m[0] for m in dst].count("/map/fused") == 1
    r = read_recording(out)
    assert len(r.derived["fused"]) == 10 and r.metadata["bishtorch"]["note"] == "x"
    assert torch.equal(r.frames.depth, read_recording(good).frames.depth)
    with pytest.raises(ValueError, match="unknown derived"):
        rec.append_derived(good, tmp_path / "bad.mcap", {"nope": 1})
    assert not (tmp_path / "bad.mcap").exists()
    with pytest.raises(RecordingError, match="no such file"):
        rec.append_derived(tmp_path / "missing.mcap", tmp_path / "bad.mcap", {"fused": fused})


def test_file_is_foxglove_protobuf(good):
    """Every channel is protobuf with a Foxglove schema; log_time = publish_time = the message's timestamp."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(good, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = {c.topic: (reader.get_summary().schemas[c.schema_id].name, c.message_encoding)
                  for c in reader.get_summary().channels.values()}
        for _, channel, msg, pb in reader.iter_decoded_messages(topics=["/camera/depth", "/tf"]):
            ts = pb.timestamp if channel.topic == "/camera/depth" else pb.transforms[0].timestamp
            assert msg.log_time == msg.publish_time == ts.seconds * 10**9 + ts.nanos
    assert topics == {"/tf_static": ("foxglove.FrameTransforms", "protobuf"),
                      "/tf": ("foxglove.FrameTransforms", "protobuf"),
                      "/camera/calibration": ("foxglove.CameraCalibration", "protobuf"),
                      "/camera/depth": ("foxglove.RawImage", "protobuf"),
                      "/camera/object_id": ("foxglove.RawImage", "protobuf"),
                      "/camera/part_label": ("foxglove.RawImage", "protobuf"),
                      "/joint_states": ("foxglove.JointStates", "protobuf")}


def test_calibration_uses_ros_pixel_centres(good):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(good, "rb") as f:
        _, _, _, cal = next(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=["/camera/calibration"]))
    assert (cal.width, cal.height) == (64, 48)
    assert list(cal.K) == [52.0, 0.0, 31.5, 0.0, 53.0, 23.5, 0.0, 0.0, 1.0]


def test_16uc1_and_no_ground_truth(scan, tmp_path):
    base = torch.eye(4, dtype=torch.float64)
    c, s = math.cos(0.3), math.sin(0.3)
    base[:3, :3] = torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=torch.float64)
    base[:3, 3] = torch.tensor([0.5, -0.2, 0.1], dtype=torch.float64)
    path = write_recording(tmp_path / "mm.mcap", scan, scan.pose, CAM, depth_encoding="16UC1", ground_truth=False,
                           base_pose=base)
    r = read_recording(path)
    assert not r.has_ground_truth and bool((r.frames.object_id == -1).all()) and bool((r.frames.part_label == -1).all())
    assert r.metadata["bishtorch"]["depth_encoding"] == "16UC1"
    valid = scan.depth > 0
    assert torch.equal(r.frames.depth > 0, valid)
    assert float((r.frames.depth - scan.depth).abs().max()) <= 0.0005 + 1e-6  # rounded to millimetres
    torch.testing.assert_close(r.poses, scan.pose, atol=1e-12, rtol=0)  # through world -> base_link -> camera
    assert r.joint_names == () and r.joint_positions.shape == (0, 0)


def test_robot_style_chain_and_tolerance(scan, tmp_path):
    """``base_link -> flange`` on /tf (stamped 2 ms after the image), hand-eye ``flange -> camera`` static."""
    hand_eye = torch.eye(4, dtype=torch.float64)
    hand_eye[:3, 3] = torch.tensor([0.03, -0.05, 0.08])
    hand_eye[:3, :3] = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    inv = torch.linalg.inv(hand_eye)
    path = tmp_path / "robot.mcap"
    with RecordingWriter(path, CAM, static=[("flange", "camera_optical", hand_eye)]) as w:
        for i, t in enumerate(TIMES):
            w.transforms(t + 2_000_000, [("base_link", "flange", scan.pose[i] @ inv)])
            w.frame(t, scan.depth[i], None)
    with pytest.raises(RecordingError, match=r"frame 0 \(t=\d+ ns\) has no pose.*base_link -> flange"):
        read_recording(path)
    r = read_recording(path, pose_tolerance_ns=5_000_000)
    assert not r.has_ground_truth and torch.equal(r.frames.depth, scan.depth)
    torch.testing.assert_close(r.poses, scan.pose, atol=1e-12, rtol=0)


def test_derived_round_trip(good, scan, tmp_path):
    g = torch.Generator().manual_seed(3)
    n = 200
    fused = SurfelMap(torch.rand(n, 3, generator=g), torch.nn.functional.normalize(torch.randn(n, 3, generator=g)),
                      torch.rand(n, generator=g) * 0.01, torch.randint(-1, 3, (n,), generator=g),
                      torch.randint(-1, 4, (n,), generator=g))
    cluster_of = torch.randint(-1, 2, (n,), generator=g)
    plane = torch.tensor([0.0, 0.01, 0.9999, -0.002], dtype=torch.float64)
    seg = type("Seg", (), {"cluster_of": cluster_of, "plane": plane})()  # duck-typed Segmentation
    parts = [SurfelCloud(f"cluster{c}", "cup", fused.points[cluster_of == c], fused.normals[cluster_of == c],
                         fused.radii[cluster_of == c], torch.randint(0, 3, (int((cluster_of == c).sum()),)),
                         ("body", "handle", "rim")) for c in (0, 1)]
    path = write_recording(tmp_path / "derived.mcap", scan, None, CAM, derived={"fused": fused, "clusters": seg,
                                                                               "parts": parts})
    d = read_recording(path).derived
    for k in ("points", "normals", "radii", "object_id", "part_label"):
        assert getattr(d["fused"], k).dtype == getattr(fused, k).dtype
        assert torch.equal(getattr(d["fused"], k), getattr(fused, k)), k
    assert torch.equal(d["clusters"]["cluster_of"], cluster_of)
    assert torch.equal(d["clusters"]["plane"], plane)
    assert len(d["parts"]) == 2
    for a, b in zip(d["parts"], parts, strict=True):
        assert (a.name, a.category, a.label_names) == (b.name, b.category, b.label_names)
        for k in ("points", "normals", "radii", "labels"):
            assert torch.equal(getattr(a, k), getattr(b, k)), k
    assert read_recording(good).derived == {}
    with pytest.raises(ValueError, match="unknown derived"):
        write_recording(tmp_path / "bad.mcap", scan, None, CAM, derived={"grasps": []})
    with pytest.raises(ValueError, match="needs derived 'fused'"):
        write_recording(tmp_path / "bad.mcap", scan, None, CAM, derived={"clusters": seg})
    assert not (tmp_path / "bad.mcap").exists()


def test_fusion_from_recording_equals_original(scan, good):
    r = read_recording(good)
    cfg = FusionCfg(voxel_size=0.02, bounds=((-0.3, -0.3, -0.05), (0.3, 0.3, 0.3)))
    a, b = fuse_frames(scan, CAM, cfg), fuse_scan(*recording_to_scan(r), cfg)
    assert len(a) > 50
    for k in ("points", "normals", "radii", "object_id", "part_label"):
        torch.testing.assert_close(getattr(b, k), getattr(a, k), atol=1e-5, rtol=0)


def test_write_is_atomic(scan, good, tmp_path):
    path = tmp_path / "atomic.mcap"
    path.write_bytes(b"old")
    bad_times = [TIMES[0], TIMES[2], TIMES[1], TIMES[3]]
    with pytest.raises(ValueError, match="frame times must increase"):
        write_recording(path, scan, None, CAM, times=bad_times)
    assert path.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["atomic.mcap"]
    write_recording(path, scan, None, CAM, times=TIMES)
    assert len(read_recording(path)) == 4 and sorted(p.name for p in tmp_path.iterdir()) == ["atomic.mcap"]


# --------------------------------------------------------------------------------------------------------- bad inputs

def test_missing_file(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        read_recording(tmp_path / "nope.mcap")


@pytest.mark.parametrize("cut", [0, 5, 100, 0.5, -200, -9, -1])
def test_truncated(good, tmp_path, cut):
    data = good.read_bytes()
    n = int(cut * len(data)) if isinstance(cut, float) else (cut if cut >= 0 else len(data) + cut)
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[:n])
    with pytest.raises(RecordingError, match="empty file" if n == 0 else "truncated") as e:
        read_recording(bad)
    assert str(bad) in str(e.value) and isinstance(e.value, ValueError)


def test_corrupt(good, tmp_path):
    from mcap.reader import make_reader

    with open(good, "rb") as f:
        chunk = max(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_length)
    data = bytearray(good.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF  # inside the compressed messages
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r"flip\.mcap: corrupt"):
        read_recording(bad)
    (tmp_path / "text.mcap").write_text("not an mcap file at all")
    with pytest.raises(RecordingError, match="corrupt"):
        read_recording(tmp_path / "text.mcap")


@pytest.mark.parametrize("topic", ["/camera/depth", "/camera/calibration", "/tf"])
def test_missing_topic(good, tmp_path, topic):
    bad = _rewrite(good, tmp_path / "drop.mcap", keep=lambda t, i, m: t != topic)
    with pytest.raises(RecordingError, match=rf"drop\.mcap: missing topics: {topic} \(foxglove\.") as e:
        read_recording(bad)
    assert all(t not in str(e.value).split("present")[0] for t in {"/camera/depth", "/camera/calibration",
                                                                   "/tf"} - {topic})


def test_missing_static_transform(good, tmp_path):
    bad = _rewrite(good, tmp_path / "nostatic.mcap", keep=lambda t, i, m: t != "/tf_static")
    with pytest.raises(RecordingError, match="no transform chain from 'world' to 'camera_optical'"):
        read_recording(bad)


def test_frame_without_pose(good, scan, tmp_path):
    bad = _rewrite(good, tmp_path / "nopose.mcap", keep=lambda t, i, m: not (t == "/tf" and i == 2))
    with pytest.raises(RecordingError, match=rf"frame 2 \(t={TIMES[2]} ns\) has no pose.*base_link -> camera_optical"):
        read_recording(bad)
    path = tmp_path / "nopose2.mcap"  # the same through the writer
    with RecordingWriter(path, CAM) as w:
        for i, t in enumerate(TIMES):
            w.frame(t, scan.depth[i], None if i == 1 else scan.pose[i])
    with pytest.raises(RecordingError, match=rf"frame 1 \(t={TIMES[1]} ns\) has no pose"):
        read_recording(path)


def test_poses_out_of_order(good, tmp_path):
    from mcap.reader import make_reader

    with open(good, "rb") as f:
        tf = [m.data for _, _, m in make_reader(f).iter_messages(topics=["/tf"])]
    swapped = {1: tf[2], 2: tf[1]}  # logged in time order, stamped out of order
    bad = _rewrite(good, tmp_path / "swap.mcap", edit=lambda t, i, m: swapped.get(i, m.data) if t == "/tf" else m.data)
    with pytest.raises(RecordingError, match=r"swap\.mcap: poses out of order on /tf: base_link -> camera_optical "
                                             r"in message 2"):
        read_recording(bad)
    with open(good, "rb") as f:
        depth = [m.data for _, _, m in make_reader(f).iter_messages(topics=["/camera/depth"])]
    swapped = {1: depth[2], 2: depth[1]}
    bad = _rewrite(good, tmp_path / "swap2.mcap",
                   edit=lambda t, i, m: swapped.get(i, m.data) if t == "/camera/depth" else m.data)
    with pytest.raises(RecordingError, match=rf"depth frames out of order: frame 2 has timestamp {TIMES[1]} ns"):
        read_recording(bad)


def test_calibration_mismatch(good, tmp_path):
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration

    def wider(t, i, m):
        if t != "/camera/calibration":
            return m.data
        cal = CameraCalibration.FromString(m.data)
        cal.width = 80
        return cal.SerializeToString()

    bad = _rewrite(good, tmp_path / "cal.mcap", edit=wider)
    with pytest.raises(RecordingError, match=r"cal\.mcap: calibration is 80 x 48 px but depth frame 0 "
                                             rf"\(t={TIMES[0]} ns\) is 64 x 48"):
        read_recording(bad)

    def changing(t, i, m):
        if t != "/camera/calibration" or i != 3:
            return m.data
        cal = CameraCalibration.FromString(m.data)
        cal.K[0] = 60.0
        return cal.SerializeToString()

    bad = _rewrite(good, tmp_path / "cal2.mcap", edit=changing)
    with pytest.raises(RecordingError, match="calibration changes during the recording"):
        read_recording(bad)


def test_missing_ground_truth_image_and_wrong_schema(good, tmp_path):
    bad = _rewrite(good, tmp_path / "gt.mcap", keep=lambda t, i, m: not (t == "/camera/object_id" and i == 3))
    with pytest.raises(RecordingError, match=rf"/camera/object_id has no image for frame 3 \(t={TIMES[3]} ns\)"):
        read_recording(bad)
    from mcap.writer import Writer

    path = tmp_path / "schema.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("foxglove.PointCloud", "jsonschema", b"{}")
        for topic in ("/camera/depth", "/camera/calibration", "/tf"):
            w.add_message(w.register_channel(topic, "json", sid), 1, b"{}", 1)
        w.finish()
    with pytest.raises(RecordingError, match=r"topic /camera/depth has schema 'foxglove.PointCloud', expected one "
                                             r"of \['foxglove.RawImage'\]"):
        read_recording(path)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("foxglove.RawImage", "jsonschema", b"{}")
        for topic in ("/camera/depth", "/camera/calibration", "/tf"):
            w.add_message(w.register_channel(topic, "json", sid), 1, b"{}", 1)
        w.finish()
    with pytest.raises(RecordingError, match="topic /camera/depth is 'json'-encoded; only protobuf"):
        read_recording(path)


def test_depth_nan_reads_as_no_return(scan, tmp_path):
    d = scan.depth.clone()
    d[:, 0, 0] = float("nan")
    path = write_recording(tmp_path / "nan.mcap", Frame(d, scan.object_id, scan.part_label, scan.normal, scan.pose),
                           None, CAM)
    r = read_recording(path)
    assert bool((r.frames.depth[:, 0, 0] == 0).all()) and bool(torch.isfinite(r.frames.depth).all())
    assert np.array_equal(r.frames.depth[:, 1:].numpy(), scan.depth[:, 1:].numpy())
