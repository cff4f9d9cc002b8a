"""Fuzz, files and readers: labelled PLY (``read_labelled_ply``), PLY through Open3D (``read_point_cloud``) and
scene maps; a header that disagrees with the data, a binary body cut short anywhere, a misspelt property type,
text values, NaN / inf coordinates and labels outside the table are :class:`FileFormatError` naming the file,
never invented or partial points."""

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bishtorch.data.rd_sim import read_labelled_ply, read_scene_map, write_labelled_ply
from bishtorch.errors import FileFormatError
from bishtorch.io.clouds import read_point_cloud
from bishtorch.io.ply import PlyFormatError
from bishtorch.structures import SurfelCloud
from tests.fuzz.counting import expect

FAST = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
N = 6


@pytest.fixture(scope="module")
def ply(tmp_path_factory) -> bytes:
    g = torch.Generator().manual_seed(0)
    c = SurfelCloud("c", "cup", torch.rand(N, 3, generator=g), torch.nn.functional.normalize(torch.rand(N, 3), dim=1),
                    torch.full((N,), 0.01), torch.tensor([0, 1, 1, 0, -1, 1]), ("body", "handle"))
    return write_labelled_ply(tmp_path_factory.mktemp("ply") / "c.ply", c).read_bytes()


def _read(tmp_path, data: bytes, reader=read_labelled_ply):
    path = tmp_path / "bad.ply"
    path.write_bytes(data)
    return reader(path)


def test_good_round_trip(ply, tmp_path):
    c = _read(tmp_path, ply)
    assert len(c) == N and c.labels.tolist() == [0, 1, 1, 0, -1, 1] and c.label_names == ("body", "handle")


@FAST
@given(cut=st.integers(0, 10_000))
def test_cut_short_anywhere(ply, tmp_path, cut):
    cut = cut % len(ply)
    with expect("files", FileFormatError, match="bad.ply: "):
        _read(tmp_path, ply[:cut])


@FAST
@given(extra=st.binary(min_size=1, max_size=40))
def test_bytes_to_spare(ply, tmp_path, extra):
    with expect("files", PlyFormatError, match="bytes to spare"):
        _read(tmp_path, ply + extra)


def _edit_header(ply: bytes, old: bytes, new: bytes) -> bytes:
    assert old in ply
    return ply.replace(old, new, 1)


@pytest.mark.parametrize("old,new,match", [
    (b"element vertex 6", b"element vertex 20", "announces 700 bytes"),
    (b"element vertex 6", b"element vertex 5", "bytes to spare"),
    (b"element vertex 6", b"element vertex six", "expected 'element NAME COUNT'"),
    (b"element vertex 6", b"element vertex -6", "expected 'element NAME COUNT'"),
    (b"property float x", b"property flaot x", "unknown property type"),
    (b"property int label", b"property integer label", "unknown property type"),
    (b"property float radius", b"property double radius", "expected a binary little-endian PLY of one vertex"),
    (b"property uchar red", b"property uchar r", "expected a binary little-endian PLY of one vertex"),
    (b"format binary_little_endian 1.0", b"format binary_big_endian 1.0", "expected a binary little-endian"),
    (b"format binary_little_endian 1.0", b"format binary 1.0", "unknown format"),
    (b"format binary_little_endian 1.0\n", b"", "no format line"),
    (b"ply\n", b"PLY\n", "not a PLY file"),
    (b"end_header", b"end_headr", "not a PLY file"),
    (b"comment category", b"frobnicate category", "unknown keyword"),
])
def test_header_edits(ply, tmp_path, old, new, match):
    with expect("files", PlyFormatError, match=match):
        _read(tmp_path, _edit_header(ply, old, new))


@pytest.mark.parametrize("field,value,match", [
    ("x", np.nan, "points: 1 of 18 values are NaN"), ("y", np.inf, "points: 1 of 18"), ("nz", -np.inf, "normals"),
    ("radius", np.nan, "radii: 1 of 6"), ("radius", -1.0, r"radii: values must lie in \[0.0"),
    ("label", 7, r"labels: values must lie in \[-1, 1\]"), ("label", -5, r"labels: values must lie in \[-1, 1\]"),
])
def test_values(ply, tmp_path, field, value, match):
    body_at = ply.index(b"end_header\n") + len(b"end_header\n")
    from bishtorch.data.rd_sim import _PLY_DTYPE

    rec = np.frombuffer(ply, _PLY_DTYPE, offset=body_at).copy()
    rec[field][2] = value
    with expect("files", PlyFormatError, match=match):
        _read(tmp_path, ply[:body_at] + rec.tobytes())


ASCII = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n"


@pytest.mark.parametrize("body,match", [
    (b"", "announces 3 rows, the body has 0"),
    (b"0 0 0\n1 0 0\n", "announces 3 rows, the body has 2"),
    (b"0 0 0\n1 0 0\n0 1 0\n0 0 1\n", "announces 3 rows, the body has 4"),
    (b"0 0 0\n1 zero 0\n0 1 0\n", "not numbers"),
    (b"0 0 0\n1 0 nan\n0 1 0\n", "1 NaN or infinite values"),
    (b"0 0 0\n1 0 inf\n0 1 0\n", "1 NaN or infinite values"),
])
def test_open3d_reader_ascii(tmp_path, body, match):
    with expect("files", FileFormatError, match=match):
        _read(tmp_path, ASCII + body, read_point_cloud)


def test_open3d_reader_binary_cut_short_and_good(tmp_path):
    head = ASCII.replace(b"ascii", b"binary_little_endian")
    body = np.arange(9, dtype="<f4").tobytes()
    pts, _, _ = _read(tmp_path, head + body, read_point_cloud)
    assert pts.shape == (3, 3) and pts[2].tolist() == [6, 7, 8]
    for cut in (0, 4, 35):
        with expect("files", PlyFormatError, match=f"the body has {cut}"):
            _read(tmp_path, head + body[:cut], read_point_cloud)
    with expect("files", PlyFormatError, match="announces 240 bytes"):
        _read(tmp_path, head.replace(b"vertex 3", b"vertex 20") + body, read_point_cloud)
    with expect("files", FileFormatError, match="1 points are NaN or infinite"):
        _read(tmp_path, head + np.array([0, 0, 0, 1, np.nan, 0, 0, 1, 0], "<f4").tobytes(), read_point_cloud)


@pytest.mark.parametrize("arrays,match", [
    ({"points": np.zeros((3, 3), np.float32)}, "needs 'points' and 'radii'"),
    ({"points": np.zeros((3, 2), np.float32), "radii": np.zeros(3, np.float32)}, "do not fit"),
    ({"points": np.zeros((3, 3), np.float32), "radii": np.zeros(4, np.float32)}, "do not fit"),
    ({"points": np.full((3, 3), np.nan, np.float32), "radii": np.zeros(3, np.float32)}, "NaN or infinite"),
])
def test_scene_map(tmp_path, arrays, match):
    path = tmp_path / "map.npz"
    np.savez(path, **arrays)
    with expect("files", FileFormatError, match=match):
        read_scene_map(path)
    path.write_bytes(path.read_bytes()[:50])
    with expect("files", FileFormatError, match="map.npz: not a readable scene map"):
        read_scene_map(path)
