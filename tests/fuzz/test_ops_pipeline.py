"""Fuzz, ``ops`` and ``pipeline`` doors: wrong shapes, dtypes, lengths, ranges and types of the kernels' and the
segmenter's arguments end as :class:`InputError` / :class:`InputTypeError` naming the argument; the segmenter's
``predict`` ignores test labels it does not need (a documented result, counted as such)."""

import dataclasses

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bishtorch.checks import check_tensor, trusted
from bishtorch.data.procedural import make_object
from bishtorch.data.surfels import SurfelCfg, mesh_to_surfels
from bishtorch.errors import InputError, InputTypeError
from bishtorch.ops.confidence import penalty_map, slab_cost_matrix
from bishtorch.ops.graphcut import alpha_expansion, graphcut_labels
from bishtorch.ops.hausdorff import row_distance
from bishtorch.ops.image_distance import image_distance
from bishtorch.ops.rasterize import label_images, rasterize_surfels
from bishtorch.ops.slab_dp import slab_dp, slab_dp_backtrack
from bishtorch.ops.slabs import HV, cut_slabs, cut_slabs_hv
from bishtorch.ops.smoothing import knn_graph, smooth_labels
from bishtorch.ops.transfer import pixel_map, transfer_labels
from bishtorch.ops.votes import Votes, argmax_votes, fill_unvoted, nearest_index, vote_labels
from bishtorch.pipeline.bank import BankCfg
from bishtorch.pipeline.match import argmin_first, category_scores, matched_pairs, select_slabs
from bishtorch.pipeline.prototypes import kmedoids, object_distance_matrix
from bishtorch.pipeline.render import RenderCfg, render_views
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.pipeline.transfer import fuse
from bishtorch.pipeline.views import ViewsCfg, camera_distance, cloud_frame
from bishtorch.structures import CloudBatch
from tests.fuzz.counting import count, expect

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                       HealthCheck.function_scoped_fixture])
CFG = SegmenterCfg(ViewsCfg(kind="fibonacci", num_views=4), RenderCfg(image_size=32), BankCfg(k_proto=1))
SURF = SurfelCfg(method="sample", num_points=300, half_diagonal_m=None, radius_rule="knn")


@pytest.fixture(scope="module")
def clouds():
    return [mesh_to_surfels(make_object(cat, 0, f"{cat}_0"), SURF) for cat in ("cup", "hammer")]


@pytest.fixture(scope="module")
def seg(clouds):
    return BishSegmenter.build(clouds, CFG)


def _rast(**kw):
    a = dict(points=torch.rand(1, 6, 3), normals=torch.rand(1, 6, 3), radii=torch.full((1, 6), 0.01),
             lengths=torch.tensor([6]), world_to_cam=torch.eye(4).expand(1, 2, 4, 4), image_size=16, focal=16.0)
    a.update(kw)
    return rasterize_surfels(**a)


OPS = [  # (call, error class, message)
    (lambda: cut_slabs(torch.zeros(8), 3), InputError, r"sil: expected shape \[\*, H, W\], got \[8\]"),
    (lambda: cut_slabs(torch.full((4, 4), 0.5), 3), InputTypeError, "sil: expected an integer tensor"),
    (lambda: cut_slabs(torch.full((4, 4), 2), 3), InputError, r"sil: values must lie in \[0, 1\]"),
    (lambda: cut_slabs(torch.zeros(4, 4, dtype=torch.bool), 0), InputError, "K: expected an integer >= 1, got 0"),
    (lambda: cut_slabs(torch.zeros(4, 4, dtype=torch.bool), 2.5), InputTypeError, "K: expected an integer"),
    (lambda: cut_slabs_hv(torch.zeros(4, 4, dtype=torch.bool), 3, "fast"), InputError, "mode must be one of"),
    (lambda: cut_slabs_hv("image", 3), InputTypeError, "sil: expected a torch.Tensor"),
    (lambda: cut_slabs_hv(torch.zeros(4, 4, dtype=torch.bool), 3, min_lines=-1), InputError, "min_lines"),
    (lambda: slab_dp(torch.rand(3, 2), 3, 2), InputTypeError, "C: expected an integer tensor"),
    (lambda: slab_dp(torch.zeros(3, dtype=torch.long), 3, 2), InputError, r"C: expected shape \[\*, Kt, Kd\]"),
    (lambda: slab_dp(torch.zeros(3, 2, dtype=torch.long), 3, 2, "exact"), InputError, "slab_dp: mode"),
    (lambda: row_distance(torch.zeros(8, dtype=torch.bool), torch.zeros(9, dtype=torch.bool)), InputError,
     r"b: expected shape \[\*, W=8\], got \[9\]"),
    (lambda: row_distance(torch.rand(8), torch.zeros(8, dtype=torch.bool)), InputTypeError, "a: expected an integer"),
    (lambda: _rast(points=torch.rand(1, 6, 2)), InputError, r"points: expected shape \[B, N, 3\], got \[1, 6, 2\]"),
    (lambda: _rast(points=torch.zeros(1, 6, 3, dtype=torch.long)), InputTypeError, "points: expected a floating"),
    (lambda: _rast(normals=torch.rand(1, 5, 3)), InputError, r"normals: expected shape \[B=1, N=6, 3\]"),
    (lambda: _rast(radii=torch.full((1, 6), -1.0)), InputError, r"radii: values must lie in \[0, inf\]"),
    (lambda: _rast(radii=torch.full((1, 6), float("nan"))), InputError, "radii: 6 of 6 values are NaN"),
    (lambda: _rast(lengths=torch.tensor([7])), InputError, r"lengths: values must lie in \[0, 6\]"),
    (lambda: _rast(lengths=torch.tensor([6.0])), InputTypeError, "lengths: expected an integer"),
    (lambda: _rast(world_to_cam=torch.eye(3).expand(1, 2, 3, 3)), InputError, r"world_to_cam: expected shape"),
    (lambda: _rast(image_size=0), InputError, "image_size: expected an integer >= 1, got 0"),
    (lambda: _rast(focal=float("inf")), InputError, "focal: expected a finite number > 0"),
    (lambda: _rast(focal=-3.0), InputError, "focal: expected a finite number > 0"),
    (lambda: _rast(backend="cuda"), InputError, "unknown backend"),
    (lambda: label_images(torch.tensor([[[3, -1]]]), torch.tensor([[0, 1]])), InputError,
     r"index: values must lie in \[-1, 1\], found \[-1, 3\]"),
    (lambda: label_images(torch.zeros(2, 1, 2, dtype=torch.long), torch.zeros(3, 2, dtype=torch.long)), InputError,
     r"index: expected shape \[B=3"),
    (lambda: label_images(torch.zeros(1, 1, 2), torch.zeros(1, 2, dtype=torch.long)), InputTypeError, "index"),
    (lambda: knn_graph(torch.rand(5, 2)), InputError, r"points: expected shape \[N, 3\]"),
    (lambda: knn_graph(torch.rand(5, 3), k=0), InputError, "k: expected an integer >= 1"),
    (lambda: knn_graph(torch.tensor([[0.0, 0, float("nan")]] * 3)), InputError, "points: 3 of 9 values are NaN"),
    (lambda: nearest_index(torch.rand(4, 3), torch.rand(4, 2)), InputError, r"ref: expected shape \[R, 3\]"),
    (lambda: nearest_index(torch.rand(4, 3, dtype=torch.float64).long(), torch.rand(4, 3)), InputTypeError, "query"),
    (lambda: slab_dp_backtrack(torch.rand(3, 2), 3, 2), InputTypeError, "C: expected an integer tensor"),
    (lambda: slab_dp_backtrack(torch.zeros(3, 2, dtype=torch.long), 4, 2), InputError, r"m, n: expected at most"),
    (lambda: slab_dp_backtrack(torch.zeros(3, 2, dtype=torch.long), -1, 2), InputError, "m: expected an integer >= 0"),
    (lambda: argmax_votes((torch.zeros(2, 3),) * 4), InputTypeError, "v: expected Votes"),
    (lambda: argmax_votes(Votes(torch.zeros(2, 3), torch.zeros(2, 2, dtype=torch.long),
                                torch.zeros(2, 3, dtype=torch.long), torch.tensor(0.0))), InputError,
     r"v.first: expected shape \[N=2, L1=3\]"),
    (lambda: alpha_expansion(torch.rand(4, 2), torch.zeros(4, 3, dtype=torch.long) + 4), InputError,
     r"idx: values must lie in \[-1, 3\]"),
    (lambda: alpha_expansion(torch.rand(4, 2), torch.zeros(4, 3, dtype=torch.long), lam=float("nan")), InputError,
     "lam: expected a finite number >= 0"),
    (lambda: alpha_expansion(torch.rand(4, 2), torch.zeros(4, 3, dtype=torch.long), init=torch.full((4,), 2)),
     InputError, r"init: values must lie in \[0, 1\]"),
    (lambda: alpha_expansion(torch.rand(4, 2), torch.zeros(4, 3, dtype=torch.long), max_cycles=0), InputError,
     "max_cycles: expected an integer >= 1"),
    (lambda: pixel_map("slabs", "slabs", HV(None, None), 8, 8), InputTypeError, "test: expected a pair with fields"),
    (lambda: pixel_map(*_slabs_hv(), HV(*(torch.zeros(1, 2, 2, dtype=torch.long),) * 2), 0, 8), InputError,
     "H: expected an integer >= 1"),
    (lambda: pixel_map(*_slabs_hv(), HV(*(torch.zeros(2, 2, 2, dtype=torch.long),) * 2), 8, 8), InputError,
     r"pairs.h: expected shape \[V=1, P, 2\]"),
    (lambda: penalty_map(_slabs_hv()[0].h, _slabs_hv()[0].h, torch.zeros(1, 2, 2), torch.zeros(1), False),
     InputTypeError, "pairs: expected an integer tensor"),
]


def _slabs_hv():
    s = cut_slabs_hv(torch.ones(1, 8, 8, dtype=torch.bool), 3)
    return s, s


def _votes(**kw):
    a = dict(points=torch.rand(4, 3), index=torch.zeros(2, 3, 3, dtype=torch.long),
             labels=torch.zeros(2, 3, 3, dtype=torch.long), weights=torch.ones(2, 3, 3), num_labels=2)
    a.update(kw)
    return vote_labels(**a)


OPS += [
    (lambda: _votes(index=torch.full((2, 3, 3), 4)), InputError, r"index: values must lie in \[-1, 3\]"),
    (lambda: _votes(labels=torch.full((2, 3, 3), 2)), InputError, r"labels: values must lie in \[-1, 1\]"),
    (lambda: _votes(weights=torch.ones(2, 3, 4)), InputError, r"weights: expected shape \[V=2, H=3, W=3\]"),
    (lambda: _votes(weights=torch.full((2, 3, 3), float("inf"))), InputError, "weights: 18 of 18"),
    (lambda: _votes(num_labels=0), InputError, "num_labels: expected an integer >= 1"),
    (lambda: _votes(points=torch.rand(4, 4)), InputError, r"points: expected shape \[N, 3\]"),
]


def _slabs():
    return cut_slabs(torch.ones(3, 8, 8, dtype=torch.bool), 2)


PIPELINE = [  # the pipeline's functions below the segmenter
    (lambda: select_slabs(torch.zeros(3), torch.tensor([0])), InputTypeError, "slabs: expected Slabs"),
    (lambda: select_slabs(_slabs(), torch.tensor([0.0])), InputTypeError, "idx: expected an integer"),
    (lambda: select_slabs(_slabs(), torch.tensor([3])), InputError, r"idx: values must lie in \[-3, 2\]"),
    (lambda: argmin_first(torch.rand(2, 3)), InputTypeError, "D: expected an integer"),
    (lambda: argmin_first(torch.zeros(2, 3, dtype=torch.long), torch.arange(4)), InputError, r"rank: expected shape"),
    (lambda: category_scores(torch.zeros(2, 3), torch.tensor([0, 1, 1]), 2, "mean"), InputError, "variant"),
    (lambda: category_scores(torch.zeros(1, 2, 3), torch.tensor([0, 1]), 2), InputError,
     r"category_of_image: expected shape \[3\], got \[2\]"),
    (lambda: category_scores(torch.zeros(2, 3), torch.tensor([0, 1, 1]), 2), InputError, r"D: expected shape"),
    (lambda: category_scores(torch.zeros(2, 3, 4), torch.tensor([0, 1, 2, 3]), 2), InputError,
     r"category_of_image: values must lie in \[0, 1\]"),
    (lambda: category_scores(torch.zeros(1, 2, 2), torch.tensor([0, 1]), 0), InputError, "num_categories"),
    (lambda: kmedoids(torch.zeros(3, 4), 2), InputError, r"dist: expected shape \[O, O\]"),
    (lambda: kmedoids(torch.zeros(0, 0), 2), InputError, "at least one object"),
    (lambda: kmedoids(torch.zeros(3, 3), 0), InputError, "k: expected an integer >= 1"),
    (lambda: kmedoids(torch.full((2, 2), float("nan")), 1), InputError, "NaN distances"),
    (lambda: kmedoids("matrix", 1), InputTypeError, "dist: expected a torch.Tensor"),
    (lambda: object_distance_matrix(torch.zeros(4, 4), torch.tensor([0, 0, 1]), 2), InputError, "object_of_image"),
    (lambda: object_distance_matrix(torch.zeros(2, 2), torch.tensor([0, 5]), 2), InputError, r"\[0, 1\]"),
    (lambda: render_views(torch.zeros(1, 3, 3), CFG.views, CFG.render), InputTypeError, "batch: expected a"),
    (lambda: render_views(CloudBatch(*(torch.zeros(1, 2, 3),) * 2, torch.zeros(1, 2), torch.zeros(1, 2).long(),
                                     torch.tensor([2])), CFG.views, {"image_size": 8}), InputTypeError, "RenderCfg"),
    (lambda: cloud_frame(torch.zeros(2, 5, 3), torch.tensor([3, 6])), InputError, r"lengths: values must lie"),
    (lambda: cloud_frame(torch.zeros(5, 3), torch.tensor([3])), InputError, r"points: expected shape \[B, N, 3\]"),
    (lambda: camera_distance(1.0, 256.0, 0), InputError, "image_size: expected an integer >= 1"),
    (lambda: camera_distance(1.0, 0.0, 256), InputError, "focal: expected a number > 0"),
    (lambda: fuse(torch.zeros(3, 3), None, 2, fusion="crf"), InputError, "fusion: expected 'knn' or 'graphcut'"),
]


def _wide():
    return cut_slabs(torch.ones(3, 8, 9, dtype=torch.bool), 2)


def _pmap():
    s = cut_slabs_hv(torch.ones(3, 8, 8, dtype=torch.bool), 2)
    return s, pixel_map(s, s, HV(*(matched_pairs(a, a)[0] for a in s)), 8, 8)


OPS += [
    (lambda: image_distance(_slabs(), _slabs(), torch.zeros(3), _slabs()), InputTypeError, "bank_h: expected Slabs"),
    (lambda: image_distance(_slabs(), _slabs(), _wide(), _slabs()), InputError,
     r"bank_h.line: expected shape \[3, K=2, W=8\], got \[3, 2, 9\]"),
    (lambda: image_distance(_slabs()._replace(line=_slabs().line.long()), _slabs(), _slabs(), _slabs()),
     InputTypeError, "test_h.line: expected a bool tensor"),
    (lambda: image_distance(_slabs()._replace(rep=_slabs().rep[:, :1]), _slabs(), _slabs(), _slabs()), InputError,
     r"test_h.rep: expected shape \[3, K=2\]"),
    (lambda: image_distance(*(_slabs(),) * 4, mode="exact"), InputError, "slab_dp: mode"),
    (lambda: slab_cost_matrix(_slabs(), _wide()), InputError, r"data.line: expected shape \[3, K=2, W=8\]"),
    (lambda: slab_cost_matrix(_slabs(), cut_slabs(torch.ones(2, 8, 8, dtype=torch.bool), 2)), InputError,
     r"data.\w+: expected shape \[3"),
    (lambda: slab_cost_matrix("slabs", _slabs()), InputTypeError, "test: expected Slabs"),
    (lambda: transfer_labels(torch.ones(3, 8, 8, dtype=torch.bool), torch.zeros(3, 8, 7, dtype=torch.long),
                             _pmap()[1]), InputError, r"data_lab: expected shape \[V=3, H=8, W=8\]"),
    (lambda: transfer_labels(torch.ones(3, 8, 8), torch.zeros(3, 8, 8, dtype=torch.long), _pmap()[1]),
     InputTypeError, "test_sil: expected an integer"),
    (lambda: transfer_labels(torch.ones(3, 8, 8, dtype=torch.bool), torch.zeros(3, 8, 8), _pmap()[1]),
     InputTypeError, "data_lab: expected an integer"),
    (lambda: transfer_labels(torch.ones(3, 8, 8, dtype=torch.bool), torch.zeros(3, 8, 8).long(), _pmap()[1], "x"),
     InputError, "mode must be one of"),
]


def _smooth(**kw):
    a = dict(points=torch.rand(4, 3), labels=torch.zeros(4, dtype=torch.long), probs=torch.rand(4, 3),
             voted=torch.ones(4, dtype=torch.bool), num_labels=2)
    a.update(kw)
    return smooth_labels(**a)


OPS += [
    (lambda: _smooth(labels=torch.full((4,), 2)), InputError, r"labels: values must lie in \[-1, 1\]"),
    (lambda: _smooth(probs=torch.rand(4, 2)), InputError, r"probs: expected shape \[N=4, 3\], got \[4, 2\]"),
    (lambda: _smooth(voted=torch.ones(5, dtype=torch.bool)), InputError, r"voted: expected shape \[N=4\]"),
    (lambda: _smooth(num_labels=0), InputError, "num_labels: expected an integer >= 1"),
    (lambda: _smooth(mode="exact"), InputError, "mode must be one of"),
    (lambda: graphcut_labels(torch.rand(4, 3), torch.rand(5, 2)), InputError, r"votes: expected shape \[N=4, L\]"),
    (lambda: graphcut_labels(torch.rand(4, 3), -torch.rand(4, 2)), InputError, r"votes: values must lie in \[0"),
    (lambda: fill_unvoted(torch.rand(4, 3), torch.zeros(4).long(), torch.ones(3, dtype=torch.bool)), InputError,
     r"voted: expected shape \[N=4\]"),
    (lambda: fill_unvoted(torch.rand(4, 3), torch.zeros(4), torch.ones(4, dtype=torch.bool)), InputTypeError,
     "labels: expected an integer"),
    (lambda: _votes(order=torch.tensor([0, 5])), InputError, r"order: values must lie in \[0, 1\]"),
]


@pytest.mark.parametrize("i", range(len(PIPELINE)), ids=lambda i: f"pipeline{i}")
def test_pipeline_doors(i):
    call, cls, match = PIPELINE[i]
    with expect("pipeline", cls, match=match):
        call()


def test_trusted_skips_only_the_value_scans():
    bad = torch.full((2, 3, 3), 9)
    with trusted():
        check_tensor("index", bad, ("*", "H", "W"), "int", low=-1, high=3)        # a value scan: skipped
        with expect("ops", InputError, match="expected shape"):                      # shapes still checked
            check_tensor("index", bad, ("*", 4, "W"), "int")
    with expect("ops", InputError, match=r"values must lie in \[-1, 3\]"):         # and on again after
        check_tensor("index", bad, ("*", "H", "W"), "int", low=-1, high=3)


@pytest.mark.parametrize("i", range(len(OPS)), ids=lambda i: f"op{i}")
def test_op_doors(i):
    call, cls, match = OPS[i]
    with expect("ops", cls, match=match):
        call()


@settings(max_examples=30, deadline=None)
@given(shape=st.lists(st.integers(0, 5), min_size=0, max_size=4), dtype=st.sampled_from(
    [torch.float32, torch.int64, torch.bool, torch.uint8]))
def test_cut_slabs_any_tensor(shape, dtype):
    """Any tensor: slabs, or a named error (never an exception from inside numpy or numba)."""
    sil = torch.zeros(shape, dtype=dtype)
    if len(shape) >= 2 and not dtype.is_floating_point and 0 not in shape[-2:]:
        out = cut_slabs(sil, 3)
        assert out.n.shape == tuple(shape[:-2]) and bool((out.n == 0).all())   # nothing in an empty image
        count("ops", "result (empty slabs)")
        return
    with expect("ops", InputTypeError if len(shape) >= 2 and dtype.is_floating_point else InputError):
        cut_slabs(sil, 3)


# --------------------------------------------------------------------------------------------------- the segmenter

def _with(c, **fields):
    """A copy of cloud ``c`` with fields replaced after construction (past the constructor's checks)."""
    out = dataclasses.replace(c)
    for k, v in fields.items():
        setattr(out, k, v)
    return out


def test_build_rejects(clouds):
    c = clouds[0]
    cases = [
        ([], InputError, "expected at least one cloud"),
        (c.points, InputTypeError, "expected a SurfelCloud or a list"),
        ([_with(c, label_names=())], InputError, "expected a table of label names"),
        ([_with(c, labels=torch.full_like(c.labels, -1))], InputError, "all are -1"),
        ([_with(c, labels=torch.full_like(c.labels, -2))], InputError, r"values must lie in \[-1, 1\]"),
        ([_with(c, labels=torch.full_like(c.labels, 9))], InputError, r"values must lie in \[-1, 1\]"),
        ([_with(c, normals=torch.full_like(c.normals, float("nan")))], InputError, "normals: 900 of 900"),
        ([_with(c, labels=c.labels[:7])], InputError, r"labels: expected shape \[N=300\], got \[7\]"),
        ([_with(c, points=c.points.numpy())], InputTypeError, "points: expected a torch.Tensor, got ndarray"),
        ([_with(c, radii=-c.radii)], InputError, r"radii: values must lie in \[0.0, inf\]"),
    ]
    for arg, cls, match in cases:
        with expect("pipeline", cls, match=match):
            BishSegmenter.build(arg, CFG)


@FAST
@given(V=st.integers(0, 9), kind=st.sampled_from(["bool", "int", "float", "list", "numpy", "2d"]))
def test_predict_view_masks(seg, clouds, V, kind):
    c = clouds[0]
    mask = torch.ones(V, dtype=torch.bool)
    views = {"bool": mask, "int": mask.long() * 2, "float": mask.float(), "list": mask.tolist(),
             "numpy": mask.numpy(), "2d": mask[None].expand(3, V)}[kind]
    if V == 4 and kind in ("bool", "list", "numpy"):
        (p,) = seg.predict(c, views=views)
        assert p.labels.shape == (len(c),)
        count("pipeline", "result (a right mask)")
        return
    cls = InputTypeError if kind == "float" or (kind == "list" and V == 0) else InputError   # [] is no bool
    with expect("pipeline", cls, match="views: "):
        seg.predict(c, views=views)


@pytest.mark.parametrize("how", ["wrong length", "float", "outside the table", "numpy"])
def test_predict_ignores_labels_it_does_not_need(seg, clouds, how):
    c = clouds[1]
    want = seg.predict(c)[0]
    bad = _with(c, labels={"wrong length": c.labels[:5], "float": c.labels.float(), "outside the table": c.labels + 50,
                  "numpy": c.labels.numpy()}[how])
    got = seg.predict(bad)[0]
    assert got.category == want.category and torch.equal(got.labels, want.labels)
    count("pipeline", "result (labels not needed)")


@pytest.mark.parametrize("arg,cls,match", [
    ("few points", InputError, "at least 10 points, got 4"),
    ("numpy cloud", InputTypeError, "expected a SurfelCloud or a list"),
    ("nan points", InputError, "points: 3 of 900 values are NaN"),
    ("empty list", InputError, "expected at least one cloud"),
    ("unknown category", InputError, "category: 'jug' not in the bank"),
])
def test_predict_and_segment_reject(seg, clouds, arg, cls, match):
    c = clouds[0]
    nan = _with(c, points=c.points.clone())
    nan.points[0] = float("nan")
    few = dataclasses.replace(c, points=c.points[:4], normals=c.normals[:4], radii=c.radii[:4], labels=c.labels[:4])
    with expect("pipeline", cls, match=match):
        if arg == "unknown category":
            seg.segment(c, "jug")
        else:
            seg.predict({"few points": few, "numpy cloud": c.points.numpy(), "nan points": nan,
                         "empty list": []}[arg])


def test_cloud_batch_door(clouds):
    with expect("pipeline", InputError, match="expected at least one cloud"):
        CloudBatch.from_clouds([])
    with expect("pipeline", InputTypeError, match=r"clouds\[0\]: expected a SurfelCloud"):
        CloudBatch.from_clouds([np.zeros((3, 3))])
