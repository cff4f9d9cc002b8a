"""Synthetic experiment run folders (the runner's format) for the summary and report tests."""

from pathlib import Path

import numpy as np

from bishtorch.provenance import read_json, write_json

# Per (rep, fold): clouds as (name, category, predicted, num_points, num_correct). Hand-computed summary:
# rep 0: cat 3/4 = 75 %, seg (90 + 70 + 150) / 400 = 77.5 %; rep 1: cat 75 %, seg (40 + 80 + 160) / 350 = 80 %.
CLOUDS = {
    (0, 0): [("A_1", "A", "A", 100, 90), ("B_1", "B", "A", 50, None)],
    (0, 1): [("A_2", "A", "A", 100, 70), ("B_2", "B", "B", 200, 150)],
    (1, 0): [("A_1", "A", "B", 100, None), ("B_1", "B", "B", 50, 40)],
    (1, 1): [("A_2", "A", "A", 100, 80), ("B_2", "B", "B", 200, 160)],
}


def make_run(root: Path, name: str = "pi1", table: str = "II", method: str = "BiSH-PA", params: dict | None = None,
             source: str = "psb", folds: dict | None = None, examples: bool = False, **fields) -> Path:
    """Write a run folder with two categories, 2 folds x 2 repetitions; cloud ``i`` (in order) takes ``i + 1`` s."""
    run_dir = root / name
    folds = CLOUDS if folds is None else folds
    if params is None:
        params = {"name": "Pi1", "image_size": 256, "k_data": 5, "k_test": 10, "num_views": 40}
    run = {"format": 1, "experiment": "test", "table": table, "name": name,
           "dataset": {"name": f"{source}2", "source": source, "categories": ["A", "B"], "num_objects": 4,
                       "clouds": "synthetic"},
           "method": method, "mode": "fidelity", "fusion": "knn", "categorize": "released",
           "orientation": "as distributed", "params": params,
           "protocol": {"folds": 2, "repetitions": 2, "seeds": [0, 1]},
           "meta": {"commit": "abc123", "device_name": "cpu (test)", "torch": "2.x", "time_utc": "now"},
           "config": {}, "status": "complete", "wall_s": 12.0, **fields}
    write_json(run_dir / "run.json", run)
    t = 0
    for (rep, fold), clouds in sorted(folds.items()):
        recs = []
        for cname, cat, pred, n, k in clouds:
            t += 1
            recs.append({"name": cname, "category": cat, "predicted": pred, "num_points": n, "num_correct": k,
                         "time_s": {"render": t / 2, "segment": t / 2, "total": float(t)}})
        write_json(run_dir / "folds" / f"r{rep:02d}_f{fold}.json",
                   {"rep": rep, "seed": rep, "fold": fold, "wall_s": 1.0, "bank_s": 0.1, "clouds": recs,
                    "error": None})
    if examples:
        rng = np.random.default_rng(0)
        (run_dir / "examples").mkdir(exist_ok=True)
        for cname, cat in (("A_1", "A"), ("B_1", "B")):
            pts = rng.normal(size=(120, 3)).astype(np.float32)
            gt = (pts[:, 2] > 0).astype(np.int64)
            np.savez(run_dir / "examples" / f"{cname}.npz", points=pts, gt=gt,
                     pred=np.where(pts[:, 0] > 1, 1 - gt, gt), label_names=np.array(["bottom", "top"]),
                     category=cat, predicted=cat)
    return run_dir


def tiny_rd(root: Path) -> Path:
    """A tiny simulated RD-like dataset (2 cups, 2 hammers in 2 scenes, an 80 x 60 camera, 6 scan poses, levels
    50 % and 100 %) built into ``root``; about 15 s."""
    from bishtorch.perception.clusters import ClusterCfg
    from bishtorch.perception.fusion import FusionCfg
    from bishtorch.scene.scan_path import ScanPathCfg
    from bishtorch.sensor.camera import CameraCfg
    from bishtorch.task.flow import ScenePipelineCfg
    from bishtorch.task.rd_build import RDSimCfg, build_rd_dataset

    cam = CameraCfg.from_fov(80, 60, CameraCfg().fov_x_deg, min_range=0.4, max_range=2.0)
    cfg = RDSimCfg(counts=(("cup", 2), ("hammer", 2)), seed=1, objects_per_scene=2, fractions=(0.5, 1.0),
                   pipeline=ScenePipelineCfg(camera=cam, fusion=FusionCfg(voxel_size=0.01),
                                             clusters=ClusterCfg(min_cluster_size=20)),
                   scan=ScanPathCfg(poses_per_arc=3, ik_starts=2, ik_iters=60))
    build_rd_dataset(root, cfg, progress=False)
    return root


COMPLETENESS_SEG = {0.25: 0.6, 0.5: 0.7, 0.75: 0.8, 1.0: 0.9}      # seg. accuracy of the synthetic runs (+0.04 filter)


def make_completeness_run(root: Path, fraction: float, view_filter: bool) -> Path:
    """A completeness-protocol run folder on a synthetic rd_sim dataset: every cloud categorized right, seg. accuracy
    ``COMPLETENESS_SEG[fraction] + 0.04 * view_filter``; views kept 8 (filter on) or 40; one object not observed
    in fold r00_f0 at 25 %; the filter falls back on B_2 at 25 %."""
    q = COMPLETENESS_SEG[fraction] + 0.04 * view_filter
    folds = {k: [(n, c, c, pts, round(pts * q)) for n, c, _, pts, _ in v] for k, v in CLOUDS.items()}
    name = f"scan{fraction}-filter_{view_filter}"
    run_dir = make_run(root, name, table="completeness", source="rd_sim", folds=folds,
                       protocol={"folds": 2, "repetitions": 2, "seeds": [0, 1], "test_fraction": fraction,
                                 "view_filter": view_filter, "bank_fraction": 1.0})
    for path in sorted((run_dir / "folds").glob("*.json")):
        rec = read_json(path)
        rec |= {"test_fraction": fraction, "view_filter": view_filter,
                "not_observed": ["C_1"] if fraction == 0.25 and path.stem == "r00_f0" else []}
        for c in rec["clouds"]:
            fallback = view_filter and fraction == 0.25 and c["name"] == "B_2"
            c |= {"fraction": fraction, "view_filter": view_filter, "views_kept": 40 if fallback or not view_filter
                  else 8, "views_used": 8, "filter_fallback": fallback}
        write_json(path, rec)
    return run_dir
