import numpy as np
import pytest

from bishtorch.io.mesh_files import MeshFormatError, parse_face_labels, parse_off

CUBE_OFF = """OFF
4 4 0
0 0 0
1 0 0
0 1 0
0 0 1
3 0 2 1
3 0 1 3
3 0 3 2
3 1 2 3
"""


class TestParseOff:
    def test_smoke(self):
        v, f = parse_off(CUBE_OFF)
        assert v.shape == (4, 3) and f.shape == (4, 3)
        np.testing.assert_array_equal(f[0], [0, 2, 1])

    def test_fast_and_slow_paths_agree(self):
        v1, f1 = parse_off(CUBE_OFF)
        v2, f2 = parse_off("# comment forces the line parser\n" + CUBE_OFF.replace("OFF\n", "OFF\n", 1))
        np.testing.assert_array_equal(v1, v2)
        np.testing.assert_array_equal(f1, f2)

    @pytest.mark.parametrize("text, problem", [
        (CUBE_OFF.rsplit("\n", 3)[0], "truncated"),
        ("OFF\n0 0 0\n", "empty mesh"),
        (CUBE_OFF.replace("3 1 2 3", "3 1 2 9"), "vertex index outside"),
        (CUBE_OFF.replace("3 1 2 3", "4 1 2 3 0"), "not a triangle"),
        (CUBE_OFF.replace("1 0 0", "nan 0 0"), "non-finite"),
        ("PLY\n", "not an OFF file"),
    ])
    def test_exception(self, text, problem):
        with pytest.raises(MeshFormatError, match=problem) as e:
            parse_off(text, "some/model.off")
        assert "some/model.off" in str(e.value)


class TestParseFaceLabels:
    def test_smoke(self):
        out = parse_face_labels("body\r\n1 2\r\nhandle\r\n3 4\r\n", 4)
        np.testing.assert_array_equal(out["body"], [0, 1])
        np.testing.assert_array_equal(out["handle"], [2, 3])

    @pytest.mark.parametrize("text, problem", [
        ("body\n1 2 3\n", "unlabelled"),
        ("body\n1 2 5\nhandle\n3 4\n", "outside 1..4"),
        ("body\n1 2\nbody\n3 4\n", "twice"),
        ("body\n1 2 3\nhandle\n3 4\n", "labelled twice"),
        ("body\n1 2 3 4\nhandle\n", "odd number"),
    ])
    def test_exception(self, text, problem):
        with pytest.raises(MeshFormatError, match=problem) as e:
            parse_face_labels(text, 4, "x/1_labels.txt")
        assert "x/1_labels.txt" in str(e.value)
