"""Collecting the runs for the report: run discovery, rows (runs pooled over repetitions), the paper's numbers,
number formatting, the completeness groups and the example clouds."""

import glob
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from bishtorch.eval.summary import RunFormatError
from bishtorch.paths import REPO_ROOT

DEFAULT_PAPER = REPO_ROOT / "experiments" / "paper_results.json"



DEFAULT_OUT = REPO_ROOT / "experiments" / "report"



DEFAULT_TITLE = "BiSH-PA reproduction: our runs beside the paper"



EXAMPLES_NOTE = "pictures of PSB models are generated locally by `bishtorch report`, not committed"



_VARIANT = ("mode", "fusion", "categorize", "orientation", "beyond")
_PAPER_VARIANT = _VARIANT[:4]          # the fields every results row has ("beyond": only runs beyond the paper)



_NA = "–"



SIMULATED = {"rd_sim": ("RD", "simulated RD-like (not the paper's real scans)")}



COMPLETENESS_TITLE = "Segmentation accuracy vs scan completeness"



def _scan_variant(run: dict) -> dict:
    """The completeness protocol's settings of a run (``{}`` for ordinary runs)."""
    proto = run.get("protocol") or {}
    if "test_fraction" not in proto and "view_filter" not in proto:
        return {}
    return {"test_fraction": proto.get("test_fraction"), "view_filter": bool(proto.get("view_filter"))}



def beyond_label(beyond: dict | None) -> str | None:
    """A compact label of a run's settings beyond the paper (``run.json``'s ``beyond_paper``), ``None`` without."""
    if not beyond:
        return None
    parts = []
    if beyond.get("k_proto") is not None:
        parts.append(f"K={beyond['k_proto']} prototypes")
    if beyond.get("top_k") is not None:
        parts.append(f"top-{beyond['top_k']} retrieval")
    turns = beyond.get("yaw_search_deg")
    if turns:
        parts.append(f"yaw search {min(turns):g}-{max(turns):g} deg ({len(turns)} turns)")
    parts += [f"{k}={v}" for k, v in sorted(beyond.items()) if k not in ("k_proto", "top_k", "yaw_search_deg")]
    return ", ".join(parts)



def _yaw(run: dict) -> float | None:
    """The pose-robustness protocol's turn of a run's test clouds (``None`` for ordinary runs)."""
    y = (run.get("protocol") or {}).get("yaw_deg")
    return None if y is None and run.get("table") != "yaw" else float(y or 0.0)



def _scan_label(scan: dict) -> str:
    if not scan:
        return ""
    f = scan.get("test_fraction")
    level = "scan " + (_NA if f is None else f"{100 * f:g} %")
    return f"{level} · filter {'on' if scan.get('view_filter') else 'off'}"



def find_runs(args: Sequence[str | Path]) -> list[Path]:
    """Run folders named by ``args``: run folders, globs, or folders searched recursively for ``run.json``.

    Raises:
        FileNotFoundError: an argument yields no run folder.
    """
    out: dict[Path, None] = {}
    for arg in args:
        arg = str(arg)
        paths = sorted(glob.glob(arg, recursive=True)) if glob.has_magic(arg) else [arg]
        found = []
        for p in map(Path, paths):
            if (p / "run.json").is_file():
                found.append(p)
            elif p.is_dir():
                found += sorted(q.parent for q in p.rglob("run.json"))
        if not found:
            raise FileNotFoundError(f"{arg}: no run folder (no run.json) found")
        out.update(dict.fromkeys(found))
    return list(out)



def _params_name(run: dict):
    params = run.get("params") or {}
    return params.get("name") or params



def _params_label(params) -> str:
    return params if isinstance(params, str) else json.dumps(params, sort_keys=True) if params else _NA



@dataclass
class Row:
    """Runs of one (table, dataset, method, params, variant), pooled."""

    table: str
    dataset: dict
    method: str
    params: object
    variant: dict
    runs: list[dict] = field(default_factory=list)
    scan: dict = field(default_factory=dict)
    #: the pose-robustness protocol's turn of the test clouds about the vertical [deg] (``None``: not turned)
    yaw_deg: float | None = None
    #: a row of an earlier report's ``results.json`` whose run folders are no longer at hand (:func:`carried_rows`)
    carried: dict | None = None

    @property
    def params_label(self) -> str:
        return _params_label(self.params)

    @property
    def label(self) -> str:
        """``"Table II, BiSH-PA Pi1 (psb15 · fidelity · ...)"``."""
        params = "" if self.params_label == _NA else f" {self.params_label}"
        return f"Table {self.table}, {self.method}{params} ({self.variant_label})"

    @property
    def variant_label(self) -> str:
        scan = [_scan_label(self.scan)] if self.scan else []
        scan += [] if self.yaw_deg is None else [f"yaw {self.yaw_deg:g} deg"]
        return " · ".join([self.dataset["name"], *(str(self.variant[k]) for k in _VARIANT if self.variant[k]), *scan])

    @property
    def slug(self) -> str:
        s = "_".join([f"t{self.table}", self.dataset["name"], self.method, self.params_label,
                      *(str(self.variant[k]) for k in _VARIANT if self.variant[k]),
                      *(f"{k}{v}" for k, v in self.scan.items()),
                      *([] if self.yaw_deg is None else [f"yaw{self.yaw_deg:g}"])])
        return re.sub(r"[^A-Za-z0-9]+", "-", s).strip("-").lower()

    @property
    def summaries(self) -> list[dict]:
        return [r["summary"] for r in self.runs]

    @cached_property
    def stats(self) -> dict:
        """Pooled numbers: accuracies averaged over all repetitions of all runs, counts summed, time per cloud the
        median of the runs' medians, stage means weighted by clouds (a carried row: the numbers it recorded)."""
        if self.carried is not None:
            c = self.carried
            return {**{k: c.get(k) for k in ("cat_acc", "seg_acc", "cat_acc_std", "seg_acc_std", "time_per_cloud_s",
                                             "n_clouds", "repetitions", "complete")},
                    "stage_means": dict(c.get("time_stage_means_s") or {}), "stage_medians": {},
                    "folds_done": None, "folds_expected": None, "failed_folds": 0, "folds": list(c.get("folds") or [])}
        per_rep = [r for s in self.summaries for r in s["per_rep"]]
        out = {}
        for m in ("cat_acc", "seg_acc"):
            v = np.array([r[m] for r in per_rep if r[m] is not None], np.float64)
            out[m] = float(v.mean()) if v.size else None
            out[m + "_std"] = float(v.std()) if v.size else None
        times = [s["time_per_cloud_s"] for s in self.summaries if s["n_clouds"]]
        weights = [s["n_clouds"] for s in self.summaries if s["n_clouds"]]
        medians = [t["median"] for t in times if t.get("median") is not None]
        out["time_per_cloud_s"] = float(np.median(medians)) if medians else None
        stages = list(dict.fromkeys(k for t in times for k in t.get("stage_means", {})))
        out["stage_means"] = {k: float(np.average([t["stage_means"].get(k, 0.0) for t in times], weights=weights))
                              for k in stages}
        out["stage_medians"] = {k: float(np.median([t["stages"][k] for t in times if k in t.get("stages", {})]))
                                for k in stages}
        out["n_clouds"] = sum(s["n_clouds"] for s in self.summaries)
        out["repetitions"] = len(per_rep)
        out["folds_done"] = sum(s["folds_done"] for s in self.summaries)
        out["folds_expected"] = sum(s["folds_expected"] for s in self.summaries)
        out["failed_folds"] = sum(len(s["failed_folds"]) for s in self.summaries)
        out["complete"] = all(s["complete"] for s in self.summaries)
        out["folds"] = sorted({r["protocol"]["folds"] for r in self.runs})
        return out

    def per_category(self) -> dict[str, dict]:
        """Per category: clouds, points and accuracies pooled over the runs (``{}`` for a carried row)."""
        pooled: dict[str, dict] = {}
        for s in self.summaries:
            for cat, v in s["per_category"].items():
                p = pooled.setdefault(cat, {"n": 0, "n_correct": 0, "points": 0, "points_correct": 0})
                for k in p:
                    p[k] += v[k]
        for p in pooled.values():
            p["cat_acc"] = 100.0 * p["n_correct"] / p["n"] if p["n"] else None
            p["seg_acc"] = 100.0 * p["points_correct"] / p["points"] if p["points"] else None
        return pooled

    def confusion(self) -> tuple[list[str], np.ndarray]:
        cats = list(dict.fromkeys(c for s in self.summaries for c in s["confusion"]["categories"]))
        idx = {c: i for i, c in enumerate(cats)}
        m = np.zeros((len(cats), len(cats)), np.int64)
        for s in self.summaries:
            sel = [idx[c] for c in s["confusion"]["categories"]]
            m[np.ix_(sel, sel)] += np.asarray(s["confusion"]["matrix"], np.int64).reshape(len(sel), len(sel))
        return cats, m

    def devices(self) -> list[str]:
        if self.carried is not None:
            return str(self.carried.get("device") or "unknown").split("; ")
        return list(dict.fromkeys(str((r.get("meta") or {}).get("device_name", "unknown")) for r in self.runs))

    def status(self) -> str:
        if self.carried is not None:
            return f"{self.carried.get('status', '?')} (carried)"
        st = self.stats
        if st["complete"]:
            return "complete"
        failed = f", {st['failed_folds']} failed" if st["failed_folds"] else ""
        return f"partial: {st['folds_done']}/{st['folds_expected']} folds{failed}"



def _row_key(row: Row, with_params: bool = True) -> tuple:
    return (row.table, row.dataset["name"], row.method,
            json.dumps(row.params, sort_keys=True) if with_params else "",
            *(str(row.variant.get(k)) for k in _VARIANT), json.dumps(row.scan, sort_keys=True), str(row.yaw_deg))



def group_runs(runs: list[dict]) -> list[Row]:
    """Group loaded runs (:func:`bishtorch.eval.summary.load_run`) into report rows, in a stable order."""
    rows: dict[tuple, Row] = {}
    for run in runs:
        variant = {**{k: run.get(k) for k in _PAPER_VARIANT}, "beyond": beyond_label(run.get("beyond_paper"))}
        row = Row(run["table"], run["dataset"], run["method"], _params_name(run), variant, scan=_scan_variant(run),
                  yaw_deg=_yaw(run))
        rows.setdefault(_row_key(row), row).runs.append(run)
    return [rows[k] for k in sorted(rows)]



_CARRIED_FIELDS = ("table", "dataset", "method", "params", *_PAPER_VARIANT, "cat_acc", "seg_acc", "n_clouds",
                   "repetitions", "complete", "status")



def carried_rows(results: list[dict], rows: list[Row], source: str) -> list[Row]:
    """Rows of an earlier report's ``results.json`` (``results``, read from ``source``) that ``rows`` do not
    replace, as carried rows: their numbers as recorded there, no per-category or per-run detail.

    A run row replaces a carried row of the same table, dataset, method, parameters and variant; in Table III
    (one column per method) a run row with tested clouds also replaces one with other parameters (a new training
    recipe replaces the old column once it has a finished fold).

    Raises:
        RunFormatError: a row lacks a field the report needs (the message names ``source``, the row and field).
    """
    have = {_row_key(r) for r in rows} | {_row_key(r, False) for r in rows if r.table == "III" and r.stats["n_clouds"]}
    out = []
    for i, res in enumerate(results):
        missing = [k for k in _CARRIED_FIELDS if not isinstance(res, dict) or k not in res]
        if missing:
            raise RunFormatError(f"{source}: row {i}: missing field(s) {', '.join(missing)}")
        row = Row(str(res["table"]), {"name": res["dataset"], "source": res.get("dataset_source")},
                  str(res["method"]), res["params"], {k: res.get(k) for k in _VARIANT},
                  scan=dict(res.get("scan") or {}), yaw_deg=res.get("yaw_deg"),
                  carried={**res, "carried_from": res.get("carried_from") or source})
        if _row_key(row) not in have and not (row.table == "III" and _row_key(row, False) in have):
            out.append(row)
    return out



class Paper:
    """The paper's numbers (``paper_results.json``)."""

    def __init__(self, data: dict):
        self.data = data
        self.datasets = data.get("datasets", {})

    def dataset_key(self, dataset: dict) -> str | None:
        """The paper's dataset matching ours (by ``dataset.source``, else by name prefix), or ``None``."""
        source = str(dataset.get("source") or "").lower()
        name = str(dataset.get("name") or "").lower()
        if source in SIMULATED:
            return SIMULATED[source][0] if SIMULATED[source][0] in self.datasets else None
        for key, d in self.datasets.items():
            if source and source == str(d.get("source_key", key)).lower():
                return key
        for key in self.datasets:
            if not source and name.startswith(key.lower()):
                return key
        return None

    def table2(self, dataset: dict, params) -> dict | None:
        t = self.data.get("table_ii", {})
        if not isinstance(params, str) or self.dataset_key(dataset) != t.get("dataset"):
            return None
        return next((r for r in t.get("rows", []) if r["params"].lower() == params.lower()), None)

    def table3(self, dataset: dict, method: str) -> dict | None:
        key = self.dataset_key(dataset)
        rows = self.data.get("table_iii", {}).get("rows", [])
        return next((r for r in rows if r["dataset"] == key and r["method"].lower() == method.lower()), None)



def _num(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)



def fmt_acc(x, std=None) -> str:
    """Accuracy in percent with 2 decimals (``± std`` when given and non-zero)."""
    if not _num(x):
        return _NA
    return f"{x:.2f} ± {std:.2f}" if _num(std) and std > 0 else f"{x:.2f}"



def fmt_diff(ours, paper) -> str:
    return f"{ours - paper:+.2f}" if _num(ours) and _num(paper) else _NA



def fmt_time(t) -> str:
    """Seconds with 2-3 significant digits."""
    if not _num(t):
        return _NA
    if isinstance(t, int):
        return str(t)
    return f"{t:.0f}" if abs(t) >= 100 else f"{t:#.3g}"



def completeness_stats(row: Row) -> dict:
    """A completeness row's pooled extras: objects not observed (summed), mean views kept and used (weighted by
    clouds), filter fallbacks (summed)."""
    if row.carried is not None:
        return dict(row.carried.get("completeness") or {})
    cs = [(s["completeness"], s["n_clouds"]) for s in row.summaries if isinstance(s.get("completeness"), dict)]
    out = {"not_observed": sum(c.get("not_observed") or 0 for c, _ in cs),
           "filter_fallbacks": sum(c.get("filter_fallbacks") or 0 for c, _ in cs)}
    for k in ("views_kept_mean", "views_used_mean"):
        vw = [(c[k], n) for c, n in cs if _num(c.get(k)) and n]
        out[k] = float(np.average([v for v, _ in vw], weights=[n for _, n in vw])) if vw else None
    return out



def _num_views(row: Row):
    return (row.runs[0].get("params") or {}).get("num_views") if row.runs else (row.carried or {}).get("num_views")



def group_label(r: Row) -> str:
    """A row's label without its scan level, filter or yaw (the line of a plot that sweeps them)."""
    return " · ".join([r.method, *([r.params_label] if r.params_label != _NA else []), r.dataset["name"],
                       *(str(r.variant[k]) for k in _VARIANT if r.variant.get(k))])



def _completeness_groups(rows: list[Row]) -> dict[str, list[Row]]:
    """Completeness rows grouped by everything but the scan level and filter (one plot / table each)."""
    groups: dict[str, list[Row]] = {}
    for r in rows:
        if r.scan and r.yaw_deg is None:
            groups.setdefault(group_label(r), []).append(r)
    for g in groups.values():
        g.sort(key=lambda r: (bool(r.scan.get("view_filter")), r.scan.get("test_fraction") or 0.0))
    return groups



def load_example(path: Path) -> dict | None:
    """A saved example (``examples/<name>.npz``: points, gt, pred, label_names, category, predicted), ``None`` when
    it lacks the points or labels."""
    with np.load(path, allow_pickle=False) as z:
        ex = {k: z[k] for k in ("points", "gt", "pred", "label_names", "category", "predicted") if k in z}
    if not {"points", "gt", "pred"} <= set(ex):
        return None
    ex.setdefault("label_names", np.array([], str))
    ex["predicted"] = str(ex.get("predicted", "?"))
    return ex



def _load_examples(row: Row, per_category: int) -> dict[str, list[tuple[str, dict]]]:
    out: dict[str, list[tuple[str, dict]]] = {}
    for run in row.runs:
        for path in sorted((Path(run["run_dir"]) / "examples").glob("*.npz")):
            ex = load_example(path)
            if ex is None:
                continue
            cat = str(ex.get("category", "?"))
            if len(out.setdefault(cat, [])) < per_category:
                out[cat].append((path.stem, ex))
    return out



def _rel(path: str | Path) -> str:
    p = Path(path).resolve()
    for base in (Path.cwd().resolve(), REPO_ROOT):
        try:
            return p.relative_to(base).as_posix()
        except ValueError:
            pass
    return p.as_posix()
