"""End-to-end BiSH-PA benchmark: one cloud categorized and segmented at Pi1 against a 15-category PSB bank.

Bank: the PSB models 2..20 of each of the 15 categories of ``configs/data/psb15.yaml`` (285 models, the paper's
count), as 3,000-point surface samples (the golden vectors' inputs), 40 views of 256x256, K_d = 5, 2 prototypes
per category. Test clouds: model 1 of each category (15 clouds, not in the bank). Timed per cloud: rendering,
slab cutting, categorization, retrieval + transfer + fusion, and the whole ``predict``. The bank is built once
and cached under ``.cache/`` (its build time is reported when it is built).

The slow reference twins are far too slow to run end to end (minutes per view); their per-cloud figure is
estimated from the component benchmarks ``render.json`` and ``bish_matching.json`` and labelled as such.

Run: ``bishtorch bench segmenter`` or ``python -m bishtorch.benchmarks.bm_segmenter``. Needs the labelled PSB.

``--source procedural`` (where the PSB cannot go, e.g. the GPU check): the 4 procedural categories, 5 bank
objects and 1 test object each, 3,000 points, same Pi1 settings; the clouds are read from ``--clouds FILE``
when it exists (they are built with trimesh, which a bare machine may lack: ``scripts/gpu_check.py prepare``
writes the file), else built and written there. ``--tiny``: 2 categories x 3 objects, 600 points, 64 px.
"""

import json
import statistics
import time
from pathlib import Path

import torch

from bishtorch import memory, paths
from bishtorch.benchmarks.common import RESULTS_DIR, sync, write_result
from bishtorch.data.dataset import DataCfg, ObjectDataset
from bishtorch.data.surfels import SurfelCfg
from bishtorch.ops.slabs import cut_slabs_hv
from bishtorch.pipeline.bank import ImageBank
from bishtorch.pipeline.render import RenderCfg, render_views
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.structures import CloudBatch
from bishtorch.threads import set_cpu_threads

CATEGORIES = ["Airplane", "Ant", "Armadillo", "Bird", "Chair", "Cup", "Fish", "FourLeg", "Glasses", "Hand",
              "Human", "Octopus", "Plier", "Table", "Teddy"]


def _timed(fn, device):
    sync(device)
    t0 = time.perf_counter()
    out = fn()
    sync(device)
    return out, time.perf_counter() - t0


PROCEDURAL = ("cup", "fourleg", "hammer", "jug")


def procedural_clouds(path: Path | None, tiny: bool = False) -> list:
    """Procedural clouds (6 per category; tiny: 3 of 2 categories), read from ``path`` if it exists, else built
    (needs trimesh) and written there."""
    from bishtorch.structures import SurfelCloud

    if path is not None and Path(path).is_file():
        return [SurfelCloud(**d) for d in torch.load(path, weights_only=False)]
    from bishtorch.data.procedural import make_object
    from bishtorch.data.surfels import mesh_to_surfels

    surfels = SurfelCfg(method="sample", num_points=600 if tiny else 3000, half_diagonal_m=0.15, radius_rule="knn")
    cats, per = (PROCEDURAL[:2], 3) if tiny else (PROCEDURAL, 6)
    clouds = [mesh_to_surfels(make_object(c, s, f"{c}_{s}"), surfels) for c in cats for s in range(per)]
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        torch.save([dict(vars(c)) for c in clouds], path)
    return clouds


def _workload(source: str, n_test: int, clouds_path: Path | None, tiny: bool, cfg: SegmenterCfg, dev):
    """``(test clouds, bank, bank build seconds or None, description)``."""
    if source == "procedural":
        clouds = procedural_clouds(clouds_path, tiny)
        test = [c for c in clouds if c.name.endswith("_0")][:n_test]
        bank_clouds = [c.to(dev) for c in clouds if not c.name.endswith("_0")]
        bank, build_s = _timed(lambda: ImageBank.build(bank_clouds, cfg.views, cfg.render, cfg.bank), dev)
        return test, bank, build_s, f"{len(test)} procedural test clouds vs a bank of {len(bank_clouds)} objects"
    data = DataCfg(source="psb", categories=CATEGORIES,
                   surfels=SurfelCfg(method="sample", num_points=3000, half_diagonal_m=0.15, radius_rule="knn"))
    ds = ObjectDataset.from_cfg(data, progress=True)
    first = {c: min(i for i, m in enumerate(ds.meshes) if m.category == c) for c in CATEGORIES}
    test_idx = sorted(first.values())[:n_test]
    bank_idx = [i for i in range(len(ds)) if i not in set(first.values())]
    bank_clouds = [c.to(dev) for c in ds.clouds(bank_idx, progress=True)]
    bank_path = paths.cache_dir() / "banks" / "bm_segmenter_psb15_pi1.pt"
    build_s = None
    try:
        bank = ImageBank.load(bank_path, cfg.views, cfg.render, cfg.bank, bank_clouds).to(dev)
    except (FileNotFoundError, ValueError):
        bank, build_s = _timed(lambda: ImageBank.build(bank_clouds, cfg.views, cfg.render, cfg.bank, True), dev)
        bank.save(bank_path)
    return ([ds.cloud(i) for i in test_idx], bank, build_s,
            f"{len(test_idx)} PSB test clouds (3000 points) vs a bank of {len(bank_idx)} models")


def run(device: str = "cpu", n_test: int = 15, repeats: int = 3, source: str = "psb", clouds: Path | None = None,
        tiny: bool = False) -> dict:
    dev = torch.device(device)
    cfg = SegmenterCfg(render=RenderCfg(image_size=64)) if tiny else SegmenterCfg()
    test_clouds, bank, build_s, what = _workload(source, n_test, clouds, tiny, cfg, dev)
    seg = BishSegmenter(bank, cfg)
    stages = {k: [] for k in ("render", "render_and_cut", "cut", "categorize", "segment", "predict")}
    correct, acc = 0, []
    for cloud in test_clouds:
        cloud = cloud.to(dev)
        for _ in range(repeats):
            r, t = _timed(lambda cloud=cloud: render_views(CloudBatch.from_clouds([cloud]), cfg.views, cfg.render),
                          dev)
            stages["render"].append(t)
            _, t = _timed(lambda r=r: cut_slabs_hv((r.index >= 0).flatten(0, 1), cfg.bish.k_test, cfg.bish.mode), dev)
            stages["cut"].append(t)
            test, t = _timed(lambda cloud=cloud: seg.render_test([cloud]), dev)
            stages["render_and_cut"].append(t)
            scores, t = _timed(lambda test=test: seg.categorize_views(test), dev)
            stages["categorize"].append(t)
            c = int(scores[0].argmin())
            pred, t = _timed(lambda cloud=cloud, test=test, c=c: seg.segment_views(cloud, test, 0, c), dev)
            stages["segment"].append(t)
            _, t = _timed(lambda cloud=cloud: seg.predict(cloud), dev)
            stages["predict"].append(t)
        ok = pred.category == cloud.category
        correct += ok
        if ok:
            acc.append(float((pred.labels == cloud.labels.to(dev)).float().mean()))
    med = {k: statistics.median(v) for k, v in stages.items()}
    result = {
        "workload": f"{what} ({bank.labels.shape[0]} images, {len(bank.categories)} categories), "
                    f"Pi1 ({cfg.render.image_size} px, K_t 10 / K_d 5, 40 views)",
        "source": source, "tiny": tiny, "threads": torch.get_num_threads(),
        "retain_freed_memory": memory.applied(),
        "median_s": med,
        "stage_medians_s": {"render": med["render"], "cut": med["cut"],
                            "test_views_other": med["render_and_cut"] - med["render"] - med["cut"],
                            "categorize": med["categorize"], "retrieve_transfer_fuse": med["segment"]},
        "stage_notes": "cut = cut_slabs_hv of the 40 rendered views alone; test_views_other = the rest of "
                       "render_test (slab preparation for matching)",
        "per_cloud_times_s": stages["predict"],
        "bank_build_s": build_s,
        "bank_images": int(bank.labels.shape[0]),
        "targets_s": {"cpu_2_cores": 0.5, "h100": 0.02},
        "released_cpp_s": 8.5, "paper_s": 10.0,
        "speedup_vs_released_cpp": 8.5 / med["predict"],
        "sanity_not_an_evaluation": {"categorized_right": f"{correct}/{len(test_clouds)}",
                                     "mean_point_accuracy_of_right_ones": statistics.mean(acc) if acc else None},
    }
    ref = _reference_estimate()
    if ref is not None:
        result["reference_twin_estimate_s"] = ref
        result["speedup_vs_reference_estimate"] = ref["total"] / med["predict"]
    write_result("segmenter", result, device=dev)
    return result


def _reference_estimate() -> dict | None:
    """Per-cloud time of the naive twins, from the component benchmarks (an estimate, not a run)."""
    try:
        render = json.loads((RESULTS_DIR / "render.json").read_text())["results"]
        bish = json.loads((RESULTS_DIR / "bish_matching.json").read_text())["results"]
    except (OSError, KeyError, ValueError):
        return None
    try:
        r = float(render["cpu"]["naive"]["extrapolated_40_views_s"])
        golden = bish["results"]["golden"]
        cut = 2 * 40 * float(golden["cut"]["naive_h_s"])    # h and v, 40 views
        pair = float(golden["match"]["naive_per_pair_s"])
    except (KeyError, TypeError, ValueError):
        return None
    n_pairs = 40 * (15 * 2 * 40) + 40 * 19 * 40            # categorization + retrieval in one category
    return {"render": r, "cut": cut, "matching": pair * n_pairs, "total": r + cut + pair * n_pairs,
            "how": "extrapolated from render.json and bish_matching.json (naive twins on a subset)"}


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--source", choices=("psb", "procedural"), default="psb")
    p.add_argument("--clouds", type=Path, default=None, help="procedural clouds file (read if present, else written)")
    p.add_argument("--tiny", action="store_true", help="procedural, 2 categories, 64 px (a smoke run)")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (bishtorch.threads.set_cpu_threads)")
    a = p.parse_args(argv)
    if a.threads:
        set_cpu_threads(a.threads)
    memory.retain_freed_memory()                        # as the bishtorch CLI does
    source = "procedural" if a.tiny else a.source
    print(json.dumps(run(a.device, repeats=a.repeats, source=source, clouds=a.clouds, tiny=a.tiny), indent=1))
    return 0


if __name__ == "__main__":
    main()
