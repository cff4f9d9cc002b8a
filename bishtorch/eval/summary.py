"""Summary of one experiment run folder (``run.json`` + ``folds/rRR_fF.json``): the paper's accuracies.

Definitions (paper, section IV-A; :mod:`bishtorch.metrics`): *cat_acc* is the percentage of test clouds whose
predicted category is right; *seg_acc* the percentage of the points of the correctly classified clouds whose
final label equals the ground truth, pooled over points. Both are computed per repetition over all the clouds of
its folds, then averaged over repetitions (Table III: 10 repetitions averaged). Per-category numbers and the
confusion matrix are pooled over repetitions; times are medians over all clouds.

Runs of the completeness protocol (fold files with ``test_fraction``, :mod:`bishtorch.eval.protocol`) also get
``completeness``: the test level, whether the viewpoint filter was on, objects not observed at that level (summed
over repetitions; the accuracies are over the observed ones), the mean number of views kept and the filter's
fallbacks.

A partial run (fold files missing, or a fold file with an ``error``) is summarized over the clouds that exist,
with ``complete: false`` and the missing / failed folds listed. ``summary.json`` records the size and mtime of
the files it was computed from, so :func:`load_run` recomputes it when they change.
"""

import math
import re
from pathlib import Path

import numpy as np

from bishtorch.errors import FileFormatError
from bishtorch.metrics import categorization_accuracy, confusion_matrix, per_category_accuracy
from bishtorch.provenance import read_json, write_json

__all__ = ["RunFormatError", "SUMMARY_FORMAT", "fold_key", "read_run_json", "summarize", "write_summary", "load_run"]

SUMMARY_FORMAT = 1
_FOLD_RE = re.compile(r"^r(\d+)_f(\d+)\.json$")
_CLOUD_FIELDS = ("name", "category", "predicted", "num_points", "num_correct")


class RunFormatError(FileFormatError):
    """A run folder file lacks a field or has one of the wrong type; the message names the file and field."""


def fold_key(rep: int, fold: int) -> str:
    """File stem of a fold file, e.g. ``r00_f3``."""
    return f"r{rep:02d}_f{fold}"


def _get(obj: dict, dotted: str, path: Path, types: tuple[type, ...], required: bool = True):
    cur = obj
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            if required:
                raise RunFormatError(f"{path}: missing field {dotted!r}")
            return None
        cur = cur[part]
    if not isinstance(cur, types) or (isinstance(cur, bool) and bool not in types):
        expected = " or ".join(t.__name__ for t in types)
        raise RunFormatError(f"{path}: field {dotted!r} is {type(cur).__name__}, expected {expected}")
    return cur


def read_run_json(run_dir: str | Path) -> dict:
    """Read and check ``run_dir/run.json`` (required: table, dataset.name, method, protocol.folds/repetitions)."""
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise RunFormatError(f"{path}: not found")
    run = read_json(path)
    if not isinstance(run, dict):
        raise RunFormatError(f"{path}: top level is {type(run).__name__}, expected an object")
    _get(run, "table", path, (str,))
    _get(run, "dataset.name", path, (str,))
    _get(run, "method", path, (str,))
    _get(run, "protocol.folds", path, (int,))
    _get(run, "protocol.repetitions", path, (int,))
    for field, types in (("params", (dict,)), ("meta", (dict,)), ("dataset.categories", (list,)),
                         ("protocol.seeds", (list,)), ("name", (str,))):
        _get(run, field, path, types, required=False)
    return run


def _read_fold(path: Path) -> dict:
    fold = read_json(path)
    if not isinstance(fold, dict):
        raise RunFormatError(f"{path}: top level is {type(fold).__name__}, expected an object")
    _get(fold, "rep", path, (int,))
    _get(fold, "fold", path, (int,))
    clouds = _get(fold, "clouds", path, (list,))
    for i, c in enumerate(clouds):
        where = f"clouds[{i}]"
        if not isinstance(c, dict):
            raise RunFormatError(f"{path}: {where} is not an object")
        for f in _CLOUD_FIELDS:
            if f not in c:
                raise RunFormatError(f"{path}: missing field '{where}.{f}'")
        if not isinstance(c["num_points"], int):
            raise RunFormatError(f"{path}: field '{where}.num_points' must be an integer")
        if c["predicted"] == c["category"] and not isinstance(c["num_correct"], int):
            raise RunFormatError(f"{path}: field '{where}.num_correct' must be an integer for a correctly "
                                 f"classified cloud ({c['name']})")
    return fold


def _fingerprint(run_dir: Path) -> list:
    files = [run_dir / "run.json", *sorted((run_dir / "folds").glob("*.json"))]
    out = []
    for f in files:
        if f.is_file():
            st = f.stat()
            out.append([f.relative_to(run_dir).as_posix(), st.st_size, st.st_mtime_ns])
    return out


def _clean(x):
    """NaN -> None (valid JSON), numpy scalars -> Python, recursively."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and math.isnan(x):
        return None
    return x


def _seg(clouds: list[dict]) -> tuple[float, int, int]:
    """Paper seg. accuracy of ``clouds`` (pooled over points of the correctly classified ones), with the counts."""
    right = [c for c in clouds if c["predicted"] == c["category"]]
    points = sum(c["num_points"] for c in right)
    hits = sum(c["num_correct"] for c in right)
    return (100.0 * hits / points if points else float("nan")), points, hits


def _seg_object_mean(clouds: list[dict]) -> float:
    """Mean over the correctly classified clouds of their own point accuracy (not the paper's pooled figure)."""
    accs = [100.0 * c["num_correct"] / c["num_points"] for c in clouds
            if c["predicted"] == c["category"] and c["num_points"] > 0]
    return float(np.mean(accs)) if accs else float("nan")


def _mean_std(values: list[float]) -> tuple[float, float]:
    v = np.asarray([x for x in values if not math.isnan(x)], np.float64)
    return (float(v.mean()), float(v.std())) if v.size else (float("nan"), float("nan"))


def summarize(run_dir: str | Path) -> dict:
    """Summary of a run folder (see the module docstring); JSON-ready, ``None`` for undefined numbers.

    Clouds of a fold file with an ``error`` are counted if present (the fold is listed in ``failed_folds``).
    ``cat_acc_std`` / ``seg_acc_std`` are population standard deviations over repetitions (0 for one).
    """
    run_dir = Path(run_dir)
    run = read_run_json(run_dir)
    n_folds, n_reps = run["protocol"]["folds"], run["protocol"]["repetitions"]
    expected = [fold_key(r, f) for r in range(n_reps) for f in range(n_folds)]
    folds, failed = {}, []
    for path in sorted((run_dir / "folds").glob("*.json")):
        m = _FOLD_RE.match(path.name)
        if not m:
            continue
        fold = _read_fold(path)
        if (fold["rep"], fold["fold"]) != (int(m[1]), int(m[2])):
            raise RunFormatError(f"{path}: fields 'rep'/'fold' are {fold['rep']}/{fold['fold']}, "
                                 f"the file name says otherwise")
        key = fold_key(fold["rep"], fold["fold"])
        folds[key] = fold
        if fold.get("error"):
            failed.append(key)
    missing = [k for k in expected if k not in folds]

    by_rep: dict[int, list[dict]] = {}
    seeds: dict[int, object] = {}
    for key in sorted(folds):
        fold = folds[key]
        by_rep.setdefault(fold["rep"], []).extend(fold["clouds"])
        seeds.setdefault(fold["rep"], fold.get("seed"))
    clouds = [c for rep in sorted(by_rep) for c in by_rep[rep]]
    listed = list(run["dataset"].get("categories") or [])
    extra = sorted(({c["category"] for c in clouds} | {c["predicted"] for c in clouds}) - set(listed))
    categories = listed + extra
    index = {name: i for i, name in enumerate(categories)}

    def ids(cs: list[dict], field: str) -> np.ndarray:
        return np.array([index[c[field]] for c in cs], np.int64)

    per_rep = []
    for rep in sorted(by_rep):
        cs = by_rep[rep]
        per_rep.append({"rep": rep, "seed": seeds[rep],
                        "cat_acc": categorization_accuracy(ids(cs, "predicted"), ids(cs, "category")),
                        "seg_acc": _seg(cs)[0], "seg_acc_object_mean": _seg_object_mean(cs), "n_clouds": len(cs)})
    cat_acc, cat_std = _mean_std([r["cat_acc"] for r in per_rep])
    seg_acc, seg_std = _mean_std([r["seg_acc"] for r in per_rep])

    gt, pred = ids(clouds, "category"), ids(clouds, "predicted")
    matrix = confusion_matrix(pred, gt, len(categories))
    cat_per = per_category_accuracy(pred, gt, len(categories))
    per_category = {}
    for i, name in enumerate(categories):
        mine = [c for c in clouds if c["category"] == name]
        if not mine:
            continue
        seg, points, hits = _seg(mine)
        per_category[name] = {"n": len(mine), "cat_acc": float(cat_per[i]), "seg_acc": seg,
                              "seg_acc_object_mean": _seg_object_mean(mine),
                              "n_correct": int(matrix[i, i]), "points": points, "points_correct": hits}

    totals = [c["time_s"]["total"] for c in clouds if isinstance(c.get("time_s"), dict) and "total" in c["time_s"]]
    stage_names = list(dict.fromkeys(k for c in clouds for k in (c.get("time_s") or {}) if k != "total"))
    stage_values = {s: [c["time_s"][s] for c in clouds if s in (c.get("time_s") or {})] for s in stage_names}
    times = {
        "median": float(np.median(totals)) if totals else float("nan"),
        "mean": float(np.mean(totals)) if totals else float("nan"),
        "stages": {s: float(np.median(v)) for s, v in stage_values.items()},
        "stage_means": {s: float(np.mean(v)) for s, v in stage_values.items()},
    }
    extra = {}
    if any("test_fraction" in f for f in folds.values()):
        kept = [c["views_kept"] for c in clouds if isinstance(c.get("views_kept"), int)]
        used = [c["views_used"] for c in clouds if isinstance(c.get("views_used"), int)]
        first = next(f for f in folds.values() if "test_fraction" in f)
        extra["completeness"] = {
            "test_fraction": first["test_fraction"], "view_filter": bool(first.get("view_filter")),
            "not_observed": sum(len(f.get("not_observed") or []) for f in folds.values()),
            "views_kept_mean": float(np.mean(kept)) if kept else float("nan"),
            "views_used_mean": float(np.mean(used)) if used else float("nan"),
            "filter_fallbacks": sum(1 for c in clouds if c.get("filter_fallback") is True),
        }
    return _clean({
        "format": SUMMARY_FORMAT,
        "cat_acc": cat_acc, "seg_acc": seg_acc, "cat_acc_std": cat_std, "seg_acc_std": seg_std,
        "seg_acc_object_mean": _mean_std([r["seg_acc_object_mean"] for r in per_rep])[0],
        "per_rep": per_rep,
        "per_category": per_category,
        "confusion": {"categories": categories, "matrix": matrix.tolist()},
        "time_per_cloud_s": times,
        "n_clouds": len(clouds),
        "n_reps": len(per_rep),
        "folds_expected": len(expected),
        "folds_done": sum(1 for k in folds if k not in failed),
        "complete": not missing and not failed,
        "missing_folds": missing,
        "failed_folds": failed,
        "status": run.get("status"),
        "fingerprint": _fingerprint(run_dir),
        **extra,
    })


def write_summary(run_dir: str | Path) -> Path:
    """Compute the summary and write ``run_dir/summary.json`` atomically; returns its path."""
    return write_json(Path(run_dir) / "summary.json", summarize(run_dir))


def load_run(run_dir: str | Path) -> dict:
    """``run.json`` with ``summary`` (from ``summary.json``, recomputed and rewritten when missing or stale) and
    ``run_dir`` added."""
    run_dir = Path(run_dir)
    run = read_run_json(run_dir)
    path = run_dir / "summary.json"
    summary = None
    if path.is_file():
        try:
            summary = read_json(path)
        except ValueError:
            summary = None
        if not (isinstance(summary, dict) and summary.get("format") == SUMMARY_FORMAT
                and summary.get("fingerprint") == _fingerprint(run_dir)):
            summary = None
    if summary is None:
        summary = summarize(run_dir)
        try:
            write_json(path, summary)
        except OSError:
            pass  # read-only run folder: use the summary in memory
    return {**run, "summary": summary, "run_dir": str(run_dir)}
