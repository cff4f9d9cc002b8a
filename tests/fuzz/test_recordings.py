"""Fuzz, recordings (MCAP): a depth encoding that disagrees with the data size (``16UC1`` carrying float32 data),
rows of another step, a zero or NaN quaternion, a file cut anywhere are :class:`RecordingError` naming the file,
topic and frame; negative depth reads as no return (documented in :mod:`bishtorch.io.recording`)."""

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bishtorch.io.recording import RecordingError, read_recording, write_recording
from bishtorch.sensor.frames import Frame
from tests.fuzz.counting import count, expect
from tests.scene.test_recording import CAM, _rewrite

FAST = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _edit(topic: str, index: int, cls, obj, fields: dict):
    """An ``edit`` of :func:`_rewrite`: message ``index`` of ``topic`` (a ``cls``) with ``obj(msg)``'s fields set
    (a callable value gets the message)."""
    def edit(t, i, m):
        if t != topic or i != index:
            return m.data
        msg = cls.FromString(m.data)
        for k, v in fields.items():
            setattr(obj(msg), k, v(msg) if callable(v) else v)
        return msg.SerializeToString()
    return edit


def _depth_edit(frame: int, **fields):
    return _edit("/camera/depth", frame, RawImage, lambda img: img, fields)


@pytest.mark.parametrize("fields,match", [
    ({"encoding": "16UC1"}, r"/camera/depth frame 1: 12288 bytes in rows of step 256 are not 48 x 64 16UC1"),
    ({"encoding": "16UC1", "step": 128}, "12288 bytes in rows of step 128 are not 48 x 64 16UC1"),
    ({"encoding": "mono16"}, "are not 48 x 64 mono16"),
    ({"data": lambda img: img.data[:-4]}, "12284 bytes in rows of step 256"),
    ({"data": lambda img: img.data + b"\0" * 8}, "12296 bytes"),
    ({"step": 255}, "rows of step 255"),
    ({"step": 320, "data": lambda img: img.data + b"\0" * 64 * 48}, "rows of step 320"),
    ({"encoding": "rgb8"}, "has encoding 'rgb8'; supported"),
    ({"encoding": "32FC1", "data": lambda img: img.data[::2], "step": 128}, "are not 48 x 64 32FC1"),
])
def test_depth_encoding_against_size(good, tmp_path, fields, match):
    bad = _rewrite(good, tmp_path / "enc.mcap", edit=_depth_edit(1, **fields))
    with expect("recordings", RecordingError, match=r"enc\.mcap: .*" + match):
        read_recording(bad)


@FAST
@given(enc=st.sampled_from(["16UC1", "mono16", "32FC1"]), step=st.integers(0, 400), extra=st.integers(-9, 9))
def test_any_step_and_size(good, tmp_path, enc, step, extra):
    def data(img):
        return img.data[:max(0, len(img.data) + extra)] if extra < 0 else img.data + b"\0" * extra
    bad = _rewrite(good, tmp_path / "any.mcap", edit=_depth_edit(2, encoding=enc, step=step, data=data))
    itemsize = 4 if enc == "32FC1" else 2
    if enc == "32FC1" and step == 256 and extra == 0:
        assert read_recording(bad).frames.depth.shape == (4, 48, 64)
        count("recordings", "result (the original frame)")
        return
    if step * 48 == 12288 + extra and 64 * itemsize <= step < 64 * itemsize + 64:
        read_recording(bad)                   # another encoding of the right size: its pixels, nothing invented
        count("recordings", "result (a consistent frame)")
        return
    with expect("recordings", RecordingError, match=r"any\.mcap: /camera/depth frame 2"):
        read_recording(bad)


def _tf_edit(message: int, **rotation):
    return _edit("/tf", message, FrameTransforms, lambda msg: msg.transforms[0].rotation, rotation)


@pytest.mark.parametrize("rotation", [dict(x=0.0, y=0.0, z=0.0, w=0.0), dict(w=float("nan")), dict(x=float("inf")),
                                      dict(x=0.0, y=0.0, z=0.0, w=1e-320)])
def test_bad_quaternion(good, tmp_path, rotation):
    bad = _rewrite(good, tmp_path / "q.mcap", edit=_tf_edit(2, **rotation))
    with expect("recordings", RecordingError, match=r"q\.mcap: /tf message 2, frame 'camera_optical' \(parent "
                                                    r"'base_link'\): invalid quaternion"):
        read_recording(bad)


@FAST
@given(cut=st.floats(0, 1, exclude_max=True))
def test_cut_anywhere(good, tmp_path, cut):
    data = good.read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[:int(cut * len(data))])
    with expect("recordings", RecordingError, match=r"cut\.mcap: "):
        read_recording(bad)


def test_negative_depth_is_no_return(scan, tmp_path):
    d = scan.depth.clone()
    d[:, 0, :5] = -0.5
    path = write_recording(tmp_path / "neg.mcap", Frame(d, scan.object_id, scan.part_label, scan.normal, scan.pose),
                           None, CAM)
    r = read_recording(path)
    assert bool((r.frames.depth[:, 0, :5] == 0).all()) and bool((r.frames.depth >= 0).all())
    assert np.array_equal(r.frames.depth[:, 1:].numpy(), scan.depth[:, 1:].numpy())
    count("recordings", "result (negative depth = no return)")


def test_recording_error_is_a_file_error():
    from bishtorch.errors import FileFormatError

    assert issubclass(RecordingError, FileFormatError) and issubclass(RecordingError, ValueError)
