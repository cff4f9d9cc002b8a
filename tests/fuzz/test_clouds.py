"""Fuzz, clouds and meshes: every bad input ends as a named project error (:mod:`bishtorch.errors`) whose message
names the argument or file, never as an exception from deep inside torch or numpy, and never silently.

Surfel clouds (``SurfelCloud``, ``check_clouds``), OFF meshes (``parse_off``, family "files"), meshes without
surface (``mesh_to_surfels``). Generated cases (hypothesis, up to 40 examples per generated test) plus hand-picked
ones; counted per family and class (:mod:`tests.fuzz.counting`).
"""

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bishtorch.checks import check_shape
from bishtorch.data.surfels import SurfelCfg, mesh_to_surfels
from bishtorch.errors import BishtorchError, FileFormatError, InputError, InputTypeError
from bishtorch.io.mesh_files import MeshFormatError, parse_off
from bishtorch.structures import LabeledMesh, SurfelCloud, check_clouds
from tests.fuzz.counting import expect

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _cloud(n=5, **kw):
    g = torch.Generator().manual_seed(0)
    f = dict(points=torch.rand(n, 3, generator=g), normals=torch.nn.functional.normalize(torch.rand(n, 3), dim=1),
             radii=torch.full((n,), 0.01), labels=torch.zeros(n, dtype=torch.long), label_names=("body", "handle"))
    f.update(kw)
    return SurfelCloud("c", "cup", **f)


class TestCloudDoor:
    def test_good_cloud_and_numpy_input(self):
        c = _cloud(points=np.random.default_rng(0).random((5, 3)), labels=[0, 1, 1, -1, 0])
        assert c.points.dtype == torch.float32 and c.labels.dtype == torch.int64 and len(c) == 5

    @FAST
    @given(field=st.sampled_from(["points", "normals"]),
           shape=st.lists(st.integers(0, 6), min_size=1, max_size=3).filter(lambda s: s != [5, 3]))
    def test_wrong_vector_shapes(self, field, shape):
        with expect("clouds", InputError, match=r"SurfelCloud 'c'\.(points|normals): expected shape"):
            _cloud(**{field: torch.zeros(shape)})

    @FAST
    @given(field=st.sampled_from(["radii", "labels"]), n=st.integers(0, 9).filter(lambda n: n != 5))
    def test_wrong_lengths(self, field, n):
        dtype = torch.long if field == "labels" else torch.float32
        with expect("clouds", InputError, match=rf"{field}: expected shape \[N=5\], got \[{n}\]"):
            _cloud(**{field: torch.zeros(n, dtype=dtype)})

    @pytest.mark.parametrize("field", ["points", "normals", "radii"])
    @pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
    def test_non_finite(self, field, bad):
        c = _cloud()
        t = getattr(c, field).clone()
        t.view(-1)[1] = bad
        with expect("clouds", InputError, match=rf"{field}: 1 of \d+ values are NaN or infinite"):
            _cloud(**{field: t})

    @pytest.mark.parametrize("field,value,cls,match", [
        ("points", torch.zeros(5, 3, dtype=torch.long), InputTypeError, "points: expected a floating-point"),
        ("labels", torch.zeros(5), InputTypeError, "labels: expected an integer tensor, got dtype torch.float32"),
        ("labels", torch.zeros(5, dtype=torch.bool), InputTypeError, "labels: expected an integer"),
        ("points", "abc", InputTypeError, "points: expected a torch.Tensor"),
        ("points", [[0, 0], [1]], InputTypeError, "ragged"),
        ("radii", torch.full((5,), -0.01), InputError, r"radii: values must lie in \[0.0, inf\]"),
        ("labels", torch.tensor([0, 1, 2, 0, 0]), InputError, r"labels: values must lie in \[-1, 1\]"),
        ("labels", torch.tensor([0, -2, 0, 0, 0]), InputError, r"labels: values must lie in \[-1, 1\]"),
    ])
    def test_wrong_types_and_ranges(self, field, value, cls, match):
        with expect("clouds", cls, match=match):
            _cloud(**{field: value})

    def test_errors_are_project_errors_and_standard_ones(self):
        with pytest.raises(BishtorchError):
            _cloud(radii=torch.zeros(2))
        with pytest.raises(ValueError):  # InputError is a ValueError, InputTypeError a TypeError
            _cloud(radii=torch.zeros(2))
        with pytest.raises(TypeError):
            _cloud(labels=torch.zeros(5))


class TestCloudList:
    """``check_clouds``: the door of every function taking clouds (bank, segmenter, batch)."""

    @pytest.mark.parametrize("clouds,cls,match", [
        (None, InputTypeError, "expected a SurfelCloud or a list"),
        ("cup", InputTypeError, "expected a SurfelCloud or a list"),
        ([], InputError, "expected at least one cloud"),
        ([torch.zeros(5, 3)], InputTypeError, r"clouds\[0\]: expected a SurfelCloud, got Tensor"),
        ((_cloud(), np.zeros((5, 3))), InputTypeError, r"clouds\[1\]: expected a SurfelCloud, got ndarray"),
    ])
    def test_not_clouds(self, clouds, cls, match):
        with expect("clouds", cls, match=match):
            check_clouds("clouds", clouds)

    @FAST
    @given(field=st.sampled_from(["points", "normals", "radii", "labels"]),
           n=st.integers(0, 8).filter(lambda n: n != 5))
    def test_field_replaced_after_construction(self, field, n):
        c = _cloud()
        setattr(c, field, torch.zeros((n, 3) if field in ("points", "normals") else (n,),
                                      dtype=torch.long if field == "labels" else torch.float32))
        with expect("clouds", InputError, match=r"SurfelCloud 'c'\.\w+: expected shape"):
            check_clouds("clouds", [c])
        if field == "labels":                      # labels are not needed to predict: that door lets them pass
            assert check_clouds("clouds", [c], labels=False)[0] is c

    @pytest.mark.parametrize("labels,match", [([0, 0, 5, 0, 0], r"\[-1, 1\]"), ([0, -3, 0, 0, 0], r"\[-1, 1\]")])
    def test_labels_outside_the_table_after_construction(self, labels, match):
        c = _cloud()
        c.labels = torch.tensor(labels)
        with expect("clouds", InputError, match=match):
            check_clouds("clouds", c)

    def test_too_few_points(self):
        with expect("clouds", InputError, match=r"clouds\[0\] \(c\): expected at least 10 points, got 5"):
            check_clouds("clouds", _cloud(), min_points=10)


class TestShapeCheck:
    @FAST
    @given(lead=st.lists(st.integers(1, 3), max_size=3), n=st.integers(1, 5))
    def test_star_and_names(self, lead, n):
        dims = {}
        check_shape("x", torch.zeros(*lead, n, 3), ("*", "N", 3), dims)
        assert dims["N"] == n
        with expect("clouds", InputError, match=rf"y: expected shape \[N={n}\]"):
            check_shape("y", torch.zeros(n + 1), ("N",), dims)


class TestOffDoor:
    GOOD = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"

    def test_good(self):
        v, f = parse_off(self.GOOD)
        assert v.shape == (3, 3) and f.tolist() == [[0, 1, 2]]

    @pytest.mark.parametrize("text,match", [
        ("OFF\n99999999999999999999 1 0\n0 0 0\n3 0 0 0\n", "truncated"),
        ("OFF\n3 99999999999999999999 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "truncated"),
        ("OFF\n20 1 0\n", "truncated"),
        ("OFF\n3 1 0\n0 0 0\n1 0 nan\n0 1 0\n3 0 1 2\n", "non-finite"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "outside 0..2"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2 0\n", "not a triangle"),
        ("OFF\n3 1 0\n0 0 x\n1 0 0\n0 1 0\n3 0 1 2\n", "3 numbers"),
        ("PLY\n", "not an OFF file"),
        ("OFF\n0 0 0\n", "empty mesh"),
    ])
    def test_rejected_with_the_file_named(self, text, match):
        with expect("files", MeshFormatError, match=match) as e:
            parse_off(text, path="bad.off")
        assert str(e.value).startswith("bad.off: ") and isinstance(e.value, FileFormatError)

    @FAST
    @given(cut=st.integers(4, len(GOOD) - 2))
    def test_cut_short_anywhere(self, cut):
        text = self.GOOD[:cut]
        try:
            v, f = parse_off(text, path="cut.off")
        except MeshFormatError:
            return
        # a prefix that parses must be a complete mesh (the last index digit is not cut off mid-number)
        assert v.shape == (3, 3) and f.shape == (1, 3)


def test_zero_area_mesh_is_not_sampled():
    mesh = LabeledMesh("flat", "cup", np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), np.array([[0, 1, 2]]),
                       np.array([0]), ("body",), source="flat.off")
    for method in ("vertices", "sample"):
        with expect("files", InputError, match="flat.off: every face has zero area"):
            mesh_to_surfels(mesh, SurfelCfg(method=method))
