"""Cross-validated BiSH-PA evaluation (the paper's protocol, section IV-A): k folds stratified by category,
repeated with several seeds; every test cloud is categorized against the prototypes of its fold's bank and
segmented with the bank images of the predicted category.

What does not depend on the fold is computed once per run (:class:`ViewStore`): every object is rendered
from the virtual views once; its label images and ``K_d`` slabs form the full image bank, its ``K_t`` slabs
are kept for its test views, and the object-to-object distances within each category are computed once. The
index images are not kept (at Pi2 they would take 6 GB for the PSB): a test cloud is rendered again when it
is tested (the renderer is deterministic, so these are the images its slabs were cut from). A fold's bank
is the subset of its training objects, with prototypes chosen by k-medoids on the submatrix of those
distances: the same bank, prototypes included, as :meth:`ImageBank.build` on the training clouds alone
(tested). Each test cloud then goes through :meth:`BishSegmenter.categorize_views` and
:meth:`BishSegmenter.segment_views`, as in :meth:`BishSegmenter.predict`.

Time per cloud is the sum of the per-cloud stages as run here: rendering (at test time, one cloud), slab
cutting (batched over a few clouds in the shared pass, divided by the batch size), categorization and
segmentation (one cloud at a time).

Completeness protocol (paper Fig. 10-12; options ``test_fraction`` and ``view_filter`` of :class:`ProtocolCfg`,
on a dataset with scan levels such as :class:`~bishtorch.data.rd_sim.RDSimDataset`): the store and the banks
are built from the dataset's own clouds (``data.rd_fraction``, the full scans at 1.0), and each test object is
replaced by its cloud at completeness ``test_fraction``; with ``view_filter`` its views are masked by
:func:`~bishtorch.perception.viewpoint_filter.viewpoint_filter` against that level's scan poses and that scene's fused
map (condition 4 runs against the real scene). A test cloud that is not the store's is rendered and its ``K_t``
slabs are cut at test time (both timed in the record); an object not observed at that level is listed in the fold
file's ``not_observed`` instead of ``clouds``. Each cloud's record then also holds ``fraction``, ``view_filter``,
``views_kept`` (virtual views the mask keeps; all of them without the filter), ``views_used`` (kept views with a
non-empty silhouette) and ``filter_fallback`` (the filter accepted no view and fell back to all). With both options
off nothing of this runs and the fold files are as before.

Pose-robustness protocol (option ``yaw_deg`` of :class:`ProtocolCfg`, beyond the paper): every test cloud is turned
about the vertical axis by ``yaw_deg`` (:func:`~bishtorch.data.orient.yaw_cloud`) before it is rendered and cut at
test time; the bank is unchanged. At a multiple of the view grid's 45-degree azimuth step the views land on views
again. With the segmenter's yaw search (``bish.yaw_search_deg``) the test cloud is rendered and cut at each turn
(timed in ``render`` and ``cut``) and each record holds the kept turn (``turn_deg``).

Outputs (atomic JSON, resumable): ``run.json``, ``folds/rXX_fY.json`` per finished fold (a fold that crashes
writes its traceback and the others go on), ``examples/<name>.npz`` for a few clouds per category and
``summary.json`` (:mod:`bishtorch.eval.summary`). A fold whose file exists is not recomputed.
"""

import io
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor
from tqdm.auto import tqdm

from bishtorch.checks import check_at_least, check_setting
from bishtorch.data.dataset import Fold, ObjectDataset, stratified_folds
from bishtorch.data.orient import yaw_cloud
from bishtorch.device import synchronize
from bishtorch.errors import FileFormatError
from bishtorch.ops.slabs import cut_slabs_hv
from bishtorch.pipeline.bank import ImageBank, render_bank_views
from bishtorch.pipeline.match import select_slabs
from bishtorch.pipeline.render import render_views
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.provenance import git_commit, read_json, write_bytes, write_json
from bishtorch.structures import CloudBatch, Slabs, SurfelCloud, concat_slabs
from bishtorch.task.bank import segmenter_cfg

RUN_FORMAT = 1
FOLD_SCHEMA = 1         # fold files are sealed (provenance.write_json(seal=...)); unsealed ones still read


@dataclass(frozen=True)
class ProtocolCfg:
    """Cross-validation protocol.

    Attributes:
        folds: ``k`` of the stratified k-fold split (paper: 4).
        repetitions: repetitions with seeds ``seed, seed + 1, ...`` (paper Table III: 10, averaged).
        seed: first fold seed.
        examples_per_category: test clouds per category whose predicted labels are saved (first repetition).
        batch_clouds: clouds rendered per call in the shared pass.
        test_fraction: completeness level of the test clouds (module docstring); ``None`` = the dataset's own
            clouds. Needs a dataset with scan levels (``data=rd_sim``).
        view_filter: mask each test cloud's views with the viewpoint-aware filter (its scan poses and scene map).
        yaw_deg: turn every test cloud by this angle (degrees) about the vertical axis; the bank is unchanged
            (module docstring). 0 = the paper's protocol.
    """

    folds: int = 4
    repetitions: int = 1
    seed: int = 0
    examples_per_category: int = 2
    batch_clouds: int = 4
    test_fraction: float | None = None
    view_filter: bool = False
    yaw_deg: float = 0.0

    def __post_init__(self):
        check_at_least(self, 2, "folds")
        check_at_least(self, 1, "repetitions", "batch_clouds")
        check_at_least(self, 0, "examples_per_category")
        f = self.test_fraction
        check_setting("test_fraction", f, f is None or 0 < f <= 1, "a number in (0, 1] or null")
        check_setting("yaw_deg", self.yaw_deg, -360.0 <= self.yaw_deg <= 360.0, "degrees in [-360, 360]")
        check_setting("yaw_deg", self.yaw_deg, not (self.yaw_deg and self.view_filter),
                      "0 with view_filter (a turned cloud leaves its scan poses)")

    @property
    def completeness(self) -> bool:
        """True when the completeness options are on (test clouds at a scan level, or the viewpoint filter)."""
        return self.test_fraction is not None or self.view_filter


class ViewStore(NamedTuple):
    """Fold-independent data of every object of a dataset (object order = dataset order = bank order).

    Attributes:
        bank: image bank of all objects, prototypes not chosen.
        object_dist: per category, ``[O_c, O_c]`` object-to-object distances (bank order).
        test_h, test_v: per object, its ``K_t`` slabs ``[V, K_t]`` of both directions.
        cut_s: per object, seconds of cutting its ``K_t`` slabs.
    """

    bank: ImageBank
    object_dist: list[Tensor]
    test_h: list[Slabs]
    test_v: list[Slabs]
    cut_s: list[float]


def build_view_store(clouds: list[SurfelCloud], cfg: SegmenterCfg, batch_clouds: int = 4,
                     progress: bool = False) -> ViewStore:
    """Render every cloud once; cut bank (``K_d``) and test (``K_t``) slabs; object distances per category.

    Args:
        clouds: labelled clouds sorted by (category, name), all on one device.
        cfg: segmenter settings (views, render, bank, bish).
    """
    order = sorted(range(len(clouds)), key=lambda i: (clouds[i].category, clouds[i].name))
    if order != list(range(len(clouds))):
        raise ValueError("build_view_store: clouds must be sorted by (category, name)")
    test_h, test_v, cut_s, bank_h, bank_v = [], [], [], [], []
    labels, lo = None, 0                                           # [O * V, H, W] int8, filled in place
    for chunk in render_bank_views(clouds, cfg.views, cfg.render, cfg.bank, batch_clouds, progress):
        b, V, H, W = chunk.index.shape
        t1 = time.perf_counter()
        th, tv = cut_slabs_hv((chunk.index >= 0).flatten(0, 1), cfg.bish.k_test, cfg.bish.mode)
        t2 = time.perf_counter()
        if labels is None:
            labels = torch.empty((len(clouds) * V, H, W), dtype=torch.int8, device=chunk.labels.device)
        labels[lo * V:(lo + b) * V] = chunk.labels
        lo += b
        bank_h.append(chunk.slabs_h)
        bank_v.append(chunk.slabs_v)
        for i in range(b):
            views = torch.arange(i * V, (i + 1) * V, device=chunk.index.device)
            test_h.append(select_slabs(th, views))
            test_v.append(select_slabs(tv, views))
            cut_s.append((t2 - t1) / b)
    bank = ImageBank.from_parts(clouds, labels, concat_slabs(bank_h), concat_slabs(bank_v),
                                cfg.views, cfg.render, cfg.bank)
    dist = bank.object_distances(cfg.bank.mode, progress)
    return ViewStore(bank, dist, test_h, test_v, cut_s)


def fold_bank(store: ViewStore, train: np.ndarray, cfg: SegmenterCfg) -> ImageBank:
    """The bank of a fold's training objects with its prototypes (= ``ImageBank.build`` on those clouds)."""
    full = store.bank
    bank = full.subset(train)
    keep = set(int(o) for o in train)
    sub = []
    for c, M in enumerate(store.object_dist):
        objs = torch.nonzero(full.object_category.cpu() == c).flatten().tolist()
        sel = [k for k, o in enumerate(objs) if o in keep]
        if sel:
            sub.append(M[sel][:, sel])
    bank.prototypes = bank.choose_prototypes(cfg.bank.k_proto, cfg.bank.proto_seed, cfg.bank.mode, object_dist=sub)
    return bank


class CloudResult(NamedTuple):
    """One test cloud's outcome (what a fold file stores) and its final labels (of ``cloud`` when given, else of
    the store's cloud)."""

    record: dict
    labels: Tensor
    cloud: SurfelCloud | None = None


class TestCloud(NamedTuple):
    """A test object's input under the completeness protocol (module docstring).

    Attributes:
        cloud: the test cloud (at the test level, on the segmenter's device).
        own: True when it is the store's cloud (its stored ``K_t`` slabs are used), else they are cut at test time.
        views: ``[V]`` bool mask of the viewpoint filter, or ``None`` (every view).
        filter_s: seconds of the viewpoint filter.
        info: extra record fields (``fraction``, ``view_filter``, ``views_kept``, ``filter_fallback``).
    """

    cloud: SurfelCloud
    own: bool
    views: Tensor | None
    filter_s: float
    info: dict


def evaluate_cloud(seg: BishSegmenter, store: ViewStore, cloud: SurfelCloud, obj: int,
                   test_cloud: TestCloud | None = None, yaw_deg: float = 0.0) -> CloudResult:
    """Categorize and segment object ``obj`` of the store (its cloud ``cloud``) with a fold's segmenter;
    ``test_cloud`` (completeness protocol) replaces the cloud, its slabs and its views; ``yaw_deg`` turns the test
    cloud (pose-robustness protocol)."""
    tc = test_cloud or TestCloud(cloud, True, None, 0.0, {})
    dev = seg.bank.labels.device
    cloud = yaw_cloud(tc.cloud, yaw_deg)
    turns = seg.cfg.bish.yaw_turns
    own = tc.own and yaw_deg == 0 and turns == (0.0,)
    t0 = time.perf_counter()
    batch = CloudBatch.from_clouds([yaw_cloud(cloud, a) for a in turns])
    index = render_views(batch, seg.cfg.views, seg.cfg.render).index  # [n, V, H, W], n turns
    synchronize(dev)
    tr = time.perf_counter()
    if own:
        h, v, cut0 = store.test_h[obj], store.test_v[obj], store.cut_s[obj]
    else:
        h, v = cut_slabs_hv((index >= 0).flatten(0, 1), seg.cfg.bish.k_test, seg.cfg.bish.mode)
        cut0 = 0.0
    test = seg.test_views(index, h, v, views=tc.views)
    t1 = time.perf_counter()
    entry, scores = seg.categorize_turns(test)
    c = int(scores[0].argmin())
    synchronize(dev)
    t2 = time.perf_counter()
    pred = seg.segment_views(cloud, test, int(entry[0]), c)
    labels = pred.labels.cpu()
    t3 = time.perf_counter()
    gt = cloud.labels.cpu()
    known = gt >= 0
    right = pred.category == cloud.category
    times = {"filter": tc.filter_s} if test_cloud is not None else {}
    times.update({"render": tr - t0, "cut": cut0 + (t1 - tr), "categorize": t2 - t1, "segment": t3 - t2})
    times["total"] = sum(times.values())
    record = {"name": cloud.name, "category": cloud.category, "predicted": pred.category,
              "num_points": int(known.sum()),
              "num_correct": int((labels[known] == gt[known]).sum()) if right else None, "time_s": times}
    if yaw_deg or len(turns) > 1:
        record.update({"yaw_deg": yaw_deg, "turn_deg": pred.turn_deg})
    if test_cloud is None:
        return CloudResult(record, labels)
    record.update({**tc.info, "views_used": int(test.valid.sum())})
    return CloudResult(record, labels, cloud)


class _TestLevel:
    """The completeness protocol's source of test clouds: the dataset at ``protocol.test_fraction``, the scan
    poses of that level and its scene maps (module docstring)."""

    def __init__(self, dataset: ObjectDataset, protocol: ProtocolCfg):
        frac = protocol.test_fraction
        if not hasattr(dataset, "at_level") or (protocol.view_filter and not hasattr(dataset, "scan_poses")):
            raise ValueError(f"protocol.test_fraction / protocol.view_filter need a dataset with scan levels, "
                             f"scan poses and scene maps (data=rd_sim); got {type(dataset).__name__}")
        self.dataset = dataset
        self.level = dataset if frac is None else dataset.at_level(frac)
        self.fraction = float(self.level.fraction)
        self.view_filter = protocol.view_filter
        self.index = {n: j for j, n in enumerate(self.level.names)}
        self._poses = None

    def get(self, obj: int, cfg: SegmenterCfg, device: torch.device) -> TestCloud | None:
        """Object ``obj``'s test input, ``None`` when it was not observed at the level."""
        j = self.index.get(self.dataset.names[obj])
        if j is None:
            return None
        own = self.level is self.dataset
        cloud = self.level.cloud(j).to(device)
        views, fallback, filter_s = None, False, 0.0
        if self.view_filter:
            from bishtorch.perception.viewpoint_filter import ViewFilterCfg, viewpoint_filter

            if self._poses is None:
                self._poses = self.level.scan_poses()
            t0 = time.perf_counter()
            with warnings.catch_warnings():      # the fallback is recorded per cloud instead
                warnings.simplefilter("ignore", RuntimeWarning)
                flt = viewpoint_filter(cloud, self._poses.to(device), self.level.scene_map(j), ViewFilterCfg(),
                                       cfg.views, cfg.render)
            synchronize(device)
            filter_s = time.perf_counter() - t0
            views, fallback = flt.mask, bool(flt.fallback)
        n_views = int(views.sum()) if views is not None else _num_views(cfg)
        info = {"fraction": self.fraction, "view_filter": self.view_filter, "views_kept": n_views,
                "filter_fallback": fallback}
        return TestCloud(cloud, own, views, filter_s, info)


def _num_views(cfg: SegmenterCfg) -> int:
    from bishtorch.pipeline.views import view_rotations

    return int(view_rotations(cfg.views).shape[0])


def run_fold(store: ViewStore, dataset: ObjectDataset, fold: Fold, cfg: SegmenterCfg, device: torch.device,
             progress: bool = False, on_cloud=None, tests: _TestLevel | None = None, yaw_deg: float = 0.0) -> dict:
    """Evaluate the test objects of one fold; ``on_cloud(obj, CloudResult)`` is called after each; ``yaw_deg`` turns
    every test cloud (pose-robustness protocol).

    ``tests`` (completeness protocol) gives each test object's cloud, slabs and views; objects it has not
    observed are listed under ``not_observed``.
    """
    t0 = time.perf_counter()
    bank = fold_bank(store, fold.train, cfg).to(device)
    seg = BishSegmenter(bank, cfg)
    bank_s = time.perf_counter() - t0
    records, unseen = [], []
    for obj in tqdm(fold.test.tolist(), desc="clouds", unit="cloud", leave=False, disable=not progress):
        if tests is None:
            res = evaluate_cloud(seg, store, dataset.cloud(obj).to(device), obj, yaw_deg=yaw_deg)
        else:
            tc = tests.get(obj, cfg, device)
            if tc is None:
                unseen.append(dataset.names[obj])
                continue
            res = evaluate_cloud(seg, store, tc.cloud, obj, tc)
        records.append(res.record)
        if on_cloud is not None:
            on_cloud(obj, res)
    out = {"bank_s": bank_s, "wall_s": time.perf_counter() - t0, "clouds": records}
    if tests is not None:
        out["not_observed"] = unseen
    return out


def fold_path(run_dir: Path, rep: int, fold: int) -> Path:
    return Path(run_dir) / "folds" / f"r{rep:02d}_f{fold}.json"


def _finished(path: Path) -> bool:
    """Whether ``path`` holds a finished fold; a torn or altered fold file is named in a warning and recomputed."""
    if not path.is_file():
        return False
    try:
        fold = read_json(path, seal=FOLD_SCHEMA)
    except FileFormatError as e:
        warnings.warn(f"recomputing the fold of a damaged file: {e}", stacklevel=3)
        return False
    return isinstance(fold, dict) and "error" in fold and fold["error"] is None


def run_cross_validation(dataset: ObjectDataset, cfg: SegmenterCfg, protocol: ProtocolCfg, run_dir: str | Path,
                         device: torch.device | str = "cpu", progress: bool = True) -> list[Path]:
    """Run (or resume) every (repetition, fold) of the protocol; returns the fold files.

    Finished folds (their file exists without an ``error``) are skipped; a fold that raises writes its
    traceback into its file and the others still run. The caller writes ``run.json`` and the summary.
    """
    run_dir = Path(run_dir)
    device = torch.device(device)
    plan = []
    for rep in range(protocol.repetitions):
        seed = protocol.seed + rep
        for k, fold in enumerate(stratified_folds(dataset.object_categories, protocol.folds, seed)):
            path = fold_path(run_dir, rep, k)
            if _finished(path):
                continue
            plan.append((rep, seed, k, fold, path))
    paths = [fold_path(run_dir, r, k) for r in range(protocol.repetitions) for k in range(protocol.folds)]
    if not plan:
        return paths
    tests = _TestLevel(dataset, protocol) if protocol.completeness else None
    clouds = [c.to(device) for c in dataset.clouds(progress=progress)]
    store = build_view_store(clouds, segmenter_cfg(cfg),
                             protocol.batch_clouds, progress)
    examples = _example_objects(dataset, protocol.examples_per_category)
    commit, dirty = git_commit()                     # per fold: a resumed run may span several commits
    for rep, seed, k, fold, path in tqdm(plan, desc="folds", unit="fold", disable=not progress):
        def save_example(obj: int, res: CloudResult, rep=rep) -> None:
            if rep == 0 and obj in examples:
                cloud = clouds[obj] if res.cloud is None else res.cloud
                _write_example(run_dir / "examples" / f"{res.record['name']}.npz", cloud, res)
        head = {"rep": rep, "seed": seed, "fold": k, "commit": commit, "dirty_worktree": dirty,
                "test": [dataset.names[i] for i in fold.test]}
        if tests is not None:
            head |= {"test_fraction": tests.fraction, "view_filter": tests.view_filter}
        if protocol.yaw_deg:
            head["yaw_deg"] = protocol.yaw_deg
        try:
            out = run_fold(store, dataset, fold, cfg, device, progress, save_example, tests, protocol.yaw_deg)
            write_json(path, {**head, **out, "error": None}, seal=FOLD_SCHEMA)
        except Exception:  # noqa: BLE001 - a crashed fold is recorded, the others go on
            write_json(path, {**head, "clouds": [], "error": traceback.format_exc()}, seal=FOLD_SCHEMA)
            if progress:
                tqdm.write(f"fold r{rep}_f{k} failed; traceback in {path}")
    return paths


def _example_objects(dataset: ObjectDataset, per_category: int) -> set[int]:
    seen: dict[str, int] = {}
    out = set()
    for i, c in enumerate(dataset.object_categories):
        if seen.get(c, 0) < per_category:
            out.add(i)
            seen[c] = seen.get(c, 0) + 1
    return out


def _write_example(path: Path, cloud: SurfelCloud, res: CloudResult) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, points=cloud.points.cpu().numpy().astype(np.float32), gt=cloud.labels.cpu().numpy(),
                        pred=res.labels.numpy(), label_names=np.array(cloud.label_names), category=cloud.category,
                        predicted=res.record["predicted"])
    write_bytes(path, buf.getvalue())
