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

Outputs (atomic JSON, resumable): ``run.json``, ``folds/rXX_fY.json`` per finished fold (a fold that crashes
writes its traceback and the others go on), ``examples/<name>.npz`` for a few clouds per category and
``summary.json`` (:mod:`bishtorch.eval.summary`). A fold whose file exists is not recomputed.
"""

import io
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor
from tqdm.auto import tqdm

from bishtorch.data.dataset import Fold, ObjectDataset, stratified_folds
from bishtorch.device import synchronize
from bishtorch.ops.slabs import cut_slabs_hv
from bishtorch.pipeline.bank import ImageBank
from bishtorch.pipeline.match import select_slabs
from bishtorch.pipeline.render import label_images, render_views
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.provenance import git_commit, read_json, write_bytes, write_json
from bishtorch.structures import CloudBatch, Slabs, SurfelCloud, concat_slabs

RUN_FORMAT = 1


@dataclass
class ProtocolCfg:
    """Cross-validation protocol.

    Attributes:
        folds: ``k`` of the stratified k-fold split (paper: 4).
        repetitions: repetitions with seeds ``seed, seed + 1, ...`` (paper Table III: 10, averaged).
        seed: first fold seed.
        examples_per_category: test clouds per category whose predicted labels are saved (first repetition).
        batch_clouds: clouds rendered per call in the shared pass.
    """

    folds: int = 4
    repetitions: int = 1
    seed: int = 0
    examples_per_category: int = 2
    batch_clouds: int = 4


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
    labels = None                                                  # [O * V, H, W] int8, filled in place
    bar = tqdm(total=len(clouds), desc="render + slabs", unit="cloud", disable=not progress)
    for lo in range(0, len(clouds), batch_clouds):
        part = clouds[lo:lo + batch_clouds]
        batch = CloudBatch.from_clouds(part)
        idx = render_views(batch, cfg.views, cfg.render).index                 # [b, V, H, W]
        synchronize(idx.device)
        t1 = time.perf_counter()
        b, V, H, W = idx.shape
        sil = (idx >= 0).reshape(b * V, H, W)
        th, tv = cut_slabs_hv(sil, cfg.bish.k_test, cfg.bish.mode)
        t2 = time.perf_counter()
        lab = label_images(idx, batch.labels).reshape(b * V, H, W)
        bh, bv = cut_slabs_hv(lab >= 0, cfg.bank.k_data, cfg.bank.mode)
        if labels is None:
            labels = torch.empty((len(clouds) * V, H, W), dtype=torch.int8, device=lab.device)
        labels[lo * V:(lo + b) * V] = lab
        bank_h.append(bh)
        bank_v.append(bv)
        for i in range(b):
            views = torch.arange(i * V, (i + 1) * V, device=idx.device)
            test_h.append(select_slabs(th, views))
            test_v.append(select_slabs(tv, views))
            cut_s.append((t2 - t1) / b)
        bar.update(b)
    bar.close()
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
    """One test cloud's outcome (what a fold file stores) and its final labels."""

    record: dict
    labels: Tensor


def evaluate_cloud(seg: BishSegmenter, store: ViewStore, cloud: SurfelCloud, obj: int) -> CloudResult:
    """Categorize and segment object ``obj`` of the store (its cloud ``cloud``) with a fold's segmenter."""
    dev = seg.bank.labels.device
    t0 = time.perf_counter()
    index = render_views(CloudBatch.from_clouds([cloud]), seg.cfg.views, seg.cfg.render).index  # [1, V, H, W]
    synchronize(dev)
    tr = time.perf_counter()
    test = seg.test_views(index, store.test_h[obj], store.test_v[obj])
    t1 = time.perf_counter()
    scores = seg.categorize_views(test)
    c = int(scores[0].argmin())
    synchronize(dev)
    t2 = time.perf_counter()
    pred = seg.segment_views(cloud, test, 0, c)
    labels = pred.labels.cpu()
    t3 = time.perf_counter()
    gt = cloud.labels.cpu()
    known = gt >= 0
    right = pred.category == cloud.category
    times = {"render": tr - t0, "cut": store.cut_s[obj] + (t1 - tr), "categorize": t2 - t1,
             "segment": t3 - t2}
    times["total"] = sum(times.values())
    record = {"name": cloud.name, "category": cloud.category, "predicted": pred.category,
              "num_points": int(known.sum()),
              "num_correct": int((labels[known] == gt[known]).sum()) if right else None,
              "time_s": times}
    return CloudResult(record, labels)


def run_fold(store: ViewStore, dataset: ObjectDataset, fold: Fold, cfg: SegmenterCfg, device: torch.device,
             progress: bool = False, on_cloud=None) -> dict:
    """Evaluate the test objects of one fold; ``on_cloud(obj, CloudResult)`` is called after each."""
    t0 = time.perf_counter()
    bank = fold_bank(store, fold.train, cfg).to(device)
    seg = BishSegmenter(bank, cfg)
    bank_s = time.perf_counter() - t0
    records = []
    for obj in tqdm(fold.test.tolist(), desc="clouds", unit="cloud", leave=False, disable=not progress):
        res = evaluate_cloud(seg, store, dataset.cloud(obj).to(device), obj)
        records.append(res.record)
        if on_cloud is not None:
            on_cloud(obj, res)
    return {"bank_s": bank_s, "wall_s": time.perf_counter() - t0, "clouds": records}


def fold_path(run_dir: Path, rep: int, fold: int) -> Path:
    return Path(run_dir) / "folds" / f"r{rep:02d}_f{fold}.json"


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
            if path.is_file() and read_json(path).get("error") is None:
                continue
            plan.append((rep, seed, k, fold, path))
    paths = [fold_path(run_dir, r, k) for r in range(protocol.repetitions) for k in range(protocol.folds)]
    if not plan:
        return paths
    clouds = [c.to(device) for c in dataset.clouds(progress=progress)]
    store = build_view_store(clouds, SegmenterCfg(cfg.views, cfg.render, cfg.bank, cfg.bish),
                             protocol.batch_clouds, progress)
    examples = _example_objects(dataset, protocol.examples_per_category)
    commit, dirty = git_commit()                     # per fold: a resumed run may span several commits
    for rep, seed, k, fold, path in tqdm(plan, desc="folds", unit="fold", disable=not progress):
        def save_example(obj: int, res: CloudResult, rep=rep) -> None:
            if rep == 0 and obj in examples:
                _write_example(run_dir / "examples" / f"{res.record['name']}.npz", clouds[obj], res)
        head = {"rep": rep, "seed": seed, "fold": k, "commit": commit, "dirty_worktree": dirty,
                "test": [dataset.names[i] for i in fold.test]}
        try:
            out = run_fold(store, dataset, fold, cfg, device, progress, save_example)
            write_json(path, {**head, **out, "error": None})
        except Exception:  # noqa: BLE001 - a crashed fold is recorded, the others go on
            write_json(path, {**head, "clouds": [], "error": traceback.format_exc()})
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
