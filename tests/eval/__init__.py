"""Synthetic experiment run folders (the runner's format) for the summary and report tests."""

from pathlib import Path

import numpy as np

from bishtorch.provenance import write_json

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
