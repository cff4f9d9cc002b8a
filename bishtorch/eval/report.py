"""The comparison report: experiment runs beside the paper's Tables II and III (Markdown, HTML, figures, JSON).

:func:`write_report` groups the runs into rows (one per table, dataset, method, parameter set and variant:
mode, fusion, categorize, orientation; runs of the same row are pooled over their repetitions), and writes to
``out_dir``: ``results.json`` (the rows), ``report.md``, a self-contained ``report.html`` (figures embedded as
base64), ``figures/*.png`` and ``figures/examples/**.png`` (segmented example clouds; pictures of PSB models,
research-only data: linked, not embedded, and meant to stay out of the repository).

Runs on the simulated RD-like dataset (``dataset.source == "rd_sim"``) are matched to the paper's RD rows but
labelled as simulated everywhere (:data:`SIMULATED`). Runs of the completeness protocol (``protocol.test_fraction`` /
``protocol.view_filter`` in ``run.json``) form one row per scan level and filter setting and feed the section
"Segmentation accuracy vs scan completeness"; the paper's Fig. 11 values are drawn beside ours only when the numbers
file has a ``fig_11`` block.

Every number comes from the run folders or from the paper's numbers file (``experiments/paper_results.json``).
"""

import base64
import glob
import html
import io
import json
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from bishtorch.eval.summary import load_run
from bishtorch.paths import REPO_ROOT
from bishtorch.provenance import read_json, write_bytes, write_json
from bishtorch.viz import PALETTE

__all__ = ["DEFAULT_OUT", "DEFAULT_PAPER", "SIMULATED", "find_runs", "group_runs", "write_report"]

DEFAULT_PAPER = REPO_ROOT / "experiments" / "paper_results.json"
DEFAULT_OUT = REPO_ROOT / "experiments" / "report"
DEFAULT_TITLE = "BiSH-PA reproduction: our runs beside the paper"
EXAMPLES_NOTE = "pictures of PSB models are generated locally by `bishtorch report`, not committed"
_VARIANT = ("mode", "fusion", "categorize", "orientation")
_NA = "–"
# Our simulated stand-ins for the paper's datasets: source -> (paper dataset, how to label it).
SIMULATED = {"rd_sim": ("RD", "simulated RD-like (not the paper's real scans)")}
COMPLETENESS_TITLE = "Segmentation accuracy vs scan completeness"


def _scan_variant(run: dict) -> dict:
    """The completeness protocol's settings of a run (``{}`` for ordinary runs)."""
    proto = run.get("protocol") or {}
    if "test_fraction" not in proto and "view_filter" not in proto:
        return {}
    return {"test_fraction": proto.get("test_fraction"), "view_filter": bool(proto.get("view_filter"))}


def _scan_label(scan: dict) -> str:
    if not scan:
        return ""
    f = scan.get("test_fraction")
    level = "scan " + (_NA if f is None else f"{100 * f:g} %")
    return f"{level} · filter {'on' if scan.get('view_filter') else 'off'}"


# ----------------------------------------------------------------------------------------------- run discovery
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


# ------------------------------------------------------------------------------------------------------ rows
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
        return " · ".join([self.dataset["name"], *(str(self.variant[k]) for k in _VARIANT if self.variant[k]), *scan])

    @property
    def slug(self) -> str:
        s = "_".join([f"t{self.table}", self.dataset["name"], self.method, self.params_label,
                      *(str(self.variant[k]) for k in _VARIANT if self.variant[k]),
                      *(f"{k}{v}" for k, v in self.scan.items())])
        return re.sub(r"[^A-Za-z0-9]+", "-", s).strip("-").lower()

    @property
    def summaries(self) -> list[dict]:
        return [r["summary"] for r in self.runs]

    @cached_property
    def stats(self) -> dict:
        """Pooled numbers: accuracies averaged over all repetitions of all runs, counts summed, time per cloud the
        median of the runs' medians, stage means weighted by clouds."""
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
        return list(dict.fromkeys(str((r.get("meta") or {}).get("device_name", "unknown")) for r in self.runs))

    def status(self) -> str:
        st = self.stats
        if st["complete"]:
            return "complete"
        failed = f", {st['failed_folds']} failed" if st["failed_folds"] else ""
        return f"partial: {st['folds_done']}/{st['folds_expected']} folds{failed}"


def group_runs(runs: list[dict]) -> list[Row]:
    """Group loaded runs (:func:`bishtorch.eval.summary.load_run`) into report rows, in a stable order."""
    rows: dict[tuple, Row] = {}
    for run in runs:
        params = _params_name(run)
        variant = {k: run.get(k) for k in _VARIANT}
        scan = _scan_variant(run)
        key = (run["table"], run["dataset"]["name"], run["method"], json.dumps(params, sort_keys=True),
               *(str(variant[k]) for k in _VARIANT), json.dumps(scan, sort_keys=True))
        rows.setdefault(key, Row(run["table"], run["dataset"], run["method"], params, variant,
                                 scan=scan)).runs.append(run)
    return [rows[k] for k in sorted(rows)]


# --------------------------------------------------------------------------------------------- paper lookup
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


# ------------------------------------------------------------------------------------------------ formatting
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


# ------------------------------------------------------------------------------------- document, md and html
@dataclass
class Image:
    rel: str          # path relative to out_dir
    png: bytes
    caption: str
    embed: bool = True


class Doc:
    """A list of blocks rendered both to Markdown and to HTML."""

    def __init__(self):
        self.blocks: list[tuple] = []

    def h(self, level: int, text: str):
        self.blocks.append(("h", level, text))

    def p(self, text: str):
        self.blocks.append(("p", text))

    def ul(self, items: list[str]):
        self.blocks.append(("ul", items))

    def table(self, header: list[str], rows: list[list[str]]):
        self.blocks.append(("table", header, rows))

    def images(self, images: list[Image]):
        if images:
            self.blocks.append(("img", images))

    def markdown(self) -> str:
        out = []
        for b in self.blocks:
            if b[0] == "h":
                out.append("#" * b[1] + " " + b[2])
            elif b[0] == "p":
                out.append(b[1])
            elif b[0] == "ul":
                out.append("\n".join(f"- {it}" for it in b[1]))
            elif b[0] == "table":
                def line(cells):
                    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"
                out.append("\n".join([line(b[1]), line(["---"] * len(b[1])), *map(line, b[2])]))
            elif b[0] == "img":
                out.append("\n\n".join(f"![{im.caption}]({im.rel})" for im in b[1]))
        return "\n\n".join(out) + "\n"

    def html(self, title: str) -> str:
        body = []
        for b in self.blocks:
            if b[0] == "h":
                body.append(f"<h{b[1]}>{_inline(b[2])}</h{b[1]}>")
            elif b[0] == "p":
                body.append(f"<p>{_inline(b[1])}</p>")
            elif b[0] == "ul":
                body.append("<ul>" + "".join(f"<li>{_inline(it)}</li>" for it in b[1]) + "</ul>")
            elif b[0] == "table":
                head = "".join(f"<th>{_inline(c)}</th>" for c in b[1])
                rows = "".join("<tr>" + "".join(f"<td>{_inline(str(c))}</td>" for c in r) + "</tr>" for r in b[2])
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
            elif b[0] == "img":
                for im in b[1]:
                    src = ("data:image/png;base64," + base64.b64encode(im.png).decode()) if im.embed else im.rel
                    body.append(f'<figure><img src="{html.escape(src)}" alt="{html.escape(im.caption)}">'
                                f"<figcaption>{_inline(im.caption)}</figcaption></figure>")
        return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
                f"<style>{_CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


_CSS = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;margin:1em 0;font-size:90%}th,td{border:1px solid #bbb;padding:3px 8px;"
        "text-align:right}th{background:#eee}td:first-child,th:first-child{text-align:left}"
        "code{background:#f3f3f3;padding:0 3px}figure{display:inline-block;margin:0.5em}"
        "img{max-width:100%}figcaption{font-size:85%;color:#555}")


def _inline(text: str) -> str:
    """The Markdown inline subset we write (``code``, **bold**, [text](link)) -> HTML."""
    s = html.escape(text, quote=False)
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    s = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", s)
    return re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', s)


# -------------------------------------------------------------------------------------------------- figures
def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return buf.getvalue()


def _colour(i: int) -> np.ndarray:
    return PALETTE[i % len(PALETTE)] / 255.0


def fig_per_category(row: Row) -> bytes:
    per = row.per_category()
    cats = list(per)
    x = np.arange(len(cats))
    fig = Figure(figsize=(max(5.0, 0.55 * len(cats) + 1.5), 3.4))
    ax = fig.add_subplot()
    for j, (m, label) in enumerate((("cat_acc", "categorization"), ("seg_acc", "segmentation"))):
        vals = [per[c][m] if per[c][m] is not None else 0.0 for c in cats]
        ax.bar(x + (j - 0.5) * 0.4, vals, 0.4, label=label, color=_colour(j))
    ax.set_xticks(x, cats, rotation=45, ha="right")
    ax.set_ylim(0, 118)
    ax.set_yticks(range(0, 101, 20))
    ax.set_ylabel("accuracy (%)")
    ax.set_title(row.label, fontsize=9)
    ax.legend(fontsize=8, loc="upper center", ncol=2, frameon=False)
    return _png(fig)


def fig_confusion(row: Row) -> bytes:
    cats, m = row.confusion()
    n = len(cats)
    fig = Figure(figsize=(0.45 * n + 2.5, 0.45 * n + 2.0))
    ax = fig.add_subplot()
    im = ax.imshow(m, cmap="Blues")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    vmax = m.max() if m.size else 0
    for (t, p), v in np.ndenumerate(m):
        if v:
            ax.text(p, t, str(v), ha="center", va="center", fontsize=7, color="white" if v > vmax / 2 else "black")
    ax.set_xticks(range(n), cats, rotation=90, fontsize=7)
    ax.set_yticks(range(n), cats, fontsize=7)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(row.label, fontsize=9)
    return _png(fig)


def fig_times(rows: list[Row], paper: Paper) -> bytes:
    """Per row, stacked bars of mean stage times (sum = mean total), a dot at the median total, the paper's bar."""
    stages = list(dict.fromkeys(s for r in rows for s in r.stats["stage_means"]))
    fig = Figure(figsize=(max(5.0, 1.1 * len(rows) + 2), 3.8))
    ax = fig.add_subplot()
    labels, paper_labelled = [], False
    for i, row in enumerate(rows):
        st = row.stats
        bottom = 0.0
        for j, s in enumerate(stages):
            v = st["stage_means"].get(s, 0.0)
            ax.bar(i - 0.2, v, 0.4, bottom=bottom, color=_colour(j), label=s if i == 0 else None)
            bottom += v
        if st["time_per_cloud_s"] is not None:
            ax.plot(i - 0.2, st["time_per_cloud_s"], "k.", label="ours, median" if i == 0 else None)
        ref = paper.table2(row.dataset, row.params)
        if ref is not None:
            ax.bar(i + 0.2, ref["time_s"], 0.4, color="0.75", hatch="//", label=None if paper_labelled else "paper")
            paper_labelled = True
        labels.append(f"{row.params_label}\n{row.variant_label}".replace(" · ", "\n"))
    ax.set_xticks(range(len(rows)), labels, fontsize=6)
    ax.set_ylabel("time per cloud (s)")
    ax.legend(fontsize=7)
    return _png(fig)


def _project(points: np.ndarray, azim: float = 35.0, elev: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Orthographic view: screen ``[N, 2]`` and depth ``[N]`` (larger = nearer)."""
    p = points - points.mean(0)
    a, e = np.radians(azim), np.radians(elev)
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(e), -np.sin(e)], [0, np.sin(e), np.cos(e)]])
    q = p @ rz.T @ rx.T
    return q[:, [0, 2]], -q[:, 1]


def _label_colours(labels: np.ndarray) -> np.ndarray:
    out = np.full((len(labels), 3), 0.8)
    ok = labels >= 0
    out[ok] = PALETTE[labels[ok] % len(PALETTE)] / 255.0
    return out


def fig_examples(examples: list[tuple[str, dict]]) -> bytes:
    """Ground truth beside our labels for each ``(name, npz contents)``."""
    fig = Figure(figsize=(5.2 * len(examples), 2.8))
    for i, (name, ex) in enumerate(examples):
        xy, depth = _project(np.asarray(ex["points"], np.float64))
        order = np.argsort(depth)
        names = [str(s) for s in np.atleast_1d(ex["label_names"])]
        for j, (key, title) in enumerate((("gt", f"{name}: ground truth"),
                                          ("pred", f"ours (predicted {ex['predicted']})"))):
            ax = fig.add_subplot(1, 2 * len(examples), 2 * i + j + 1)
            labels = np.asarray(ex[key]).astype(np.int64)
            size = float(np.clip(3000.0 / max(len(order), 1), 0.5, 6.0))
            ax.scatter(xy[order, 0], xy[order, 1], s=size, c=_label_colours(labels[order]), linewidths=0)
            ax.set_aspect("equal")
            ax.axis("off")
            ax.set_title(title, fontsize=7)
            if key == "gt":
                present = sorted(set(np.asarray(ex["gt"]).tolist()) | set(np.asarray(ex["pred"]).tolist()))
                handles = [ax.scatter([], [], s=12, color=_colour(k), label=names[k] if k < len(names) else str(k))
                           for k in present if k >= 0]
                if handles:
                    ax.legend(handles=handles, fontsize=6, loc="upper center", bbox_to_anchor=(0.5, 0.0),
                              ncol=min(len(handles), 4), frameon=False)
    return _png(fig)


def _load_examples(row: Row, per_category: int) -> dict[str, list[tuple[str, dict]]]:
    out: dict[str, list[tuple[str, dict]]] = {}
    for run in row.runs:
        for path in sorted((Path(run["run_dir"]) / "examples").glob("*.npz")):
            with np.load(path, allow_pickle=False) as z:
                ex = {k: z[k] for k in ("points", "gt", "pred", "label_names", "category", "predicted") if k in z}
            if not {"points", "gt", "pred"} <= set(ex):
                continue
            ex.setdefault("label_names", np.array([], str))
            cat = str(ex.get("category", "?"))
            ex["predicted"] = str(ex.get("predicted", "?"))
            if len(out.setdefault(cat, [])) < per_category:
                out[cat].append((path.stem, ex))
    return out


# --------------------------------------------------------------------------------------------------- writing
def _write_bytes(path: Path, data: bytes) -> Path:
    return write_bytes(path, data)


def _rel(path: str | Path) -> str:
    p = Path(path).resolve()
    for base in (Path.cwd().resolve(), REPO_ROOT):
        try:
            return p.relative_to(base).as_posix()
        except ValueError:
            pass
    return p.as_posix()


def _results_rows(rows: list[Row], paper: Paper) -> list[dict]:
    out = []
    for row in rows:
        st = row.stats
        ref = (paper.table2(row.dataset, row.params) if row.table == "II" else
               paper.table3(row.dataset, row.method) if row.table == "III" else None)
        out.append({
            "table": row.table, "dataset": row.dataset["name"], "dataset_source": row.dataset.get("source"),
            "method": row.method, **row.variant, "params": row.params,
            "cat_acc": st["cat_acc"], "seg_acc": st["seg_acc"],
            "cat_acc_std": st["cat_acc_std"], "seg_acc_std": st["seg_acc_std"],
            "time_per_cloud_s": st["time_per_cloud_s"], "time_stage_means_s": st["stage_means"],
            "device": "; ".join(row.devices()),
            "commit": sorted({str((r.get("meta") or {}).get("commit", "unknown")) for r in row.runs}),
            "runs": [_rel(r["run_dir"]) for r in row.runs],
            "n_clouds": st["n_clouds"], "repetitions": st["repetitions"], "complete": st["complete"],
            "status": row.status(),
            "paper": None if ref is None else {k: ref.get(k) for k in ("cat_acc", "seg_acc", "time_s") if k in ref},
        })
        sim = SIMULATED.get(str(row.dataset.get("source") or "").lower())
        if sim is not None:
            out[-1]["simulated"] = sim[1]
        if row.scan:
            out[-1]["scan"] = row.scan
            out[-1]["completeness"] = completeness_stats(row)
    return out


def _header(doc: Doc, rows: list[Row], runs: list[dict], paper: Paper) -> None:
    doc.p(f"Generated by `bishtorch report` at {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} "
          f"from {len(runs)} run folder(s); paper numbers from `experiments/paper_results.json` "
          f"({paper.data.get('paper', {}).get('title', 'the paper')}).")
    doc.h(2, "What was run")
    items = []
    datasets = {r["dataset"]["name"]: r["dataset"] for r in runs}
    for name, d in datasets.items():
        cats = d.get("categories") or []
        desc = f"dataset **{name}** (source `{d.get('source', '?')}`): {d.get('num_objects', '?')} objects"
        desc += f", {len(cats)} categories ({', '.join(cats)})" if cats else ""
        desc += f"; clouds: {d['clouds']}" if d.get("clouds") else ""
        items.append(desc)
    items.append("methods: " + ", ".join(dict.fromkeys(r["method"] for r in runs)))
    for k in _VARIANT:
        vals = list(dict.fromkeys(str(r.get(k)) for r in runs if r.get(k) is not None))
        if vals:
            items.append(f"{k}: " + ", ".join(vals))
    metas = [r.get("meta") or {} for r in runs]
    items.append("hardware: " + "; ".join(dict.fromkeys(str(m.get("device_name", "unknown")) for m in metas)))
    commits = dict.fromkeys(f"`{str(m.get('commit', 'unknown'))[:12]}`" + (" (dirty worktree)"
                            if m.get("dirty_worktree") else "") for m in metas)
    items.append("commit: " + ", ".join(commits))
    torch_v = list(dict.fromkeys(str(m["torch"]) for m in metas if "torch" in m))
    if torch_v:
        items.append("torch: " + ", ".join(torch_v))
    doc.ul(items)

    doc.h(2, "Differences from the paper's setting")
    diffs = []
    for name, d in datasets.items():
        key = paper.dataset_key(d)
        if key is None:
            diffs.append(f"dataset {name}: no counterpart in the paper (paper columns left empty)")
            continue
        pd = paper.datasets[key]
        sim = SIMULATED.get(str(d.get("source") or "").lower())
        ours = f"{d.get('num_objects', '?')} objects, {len(d.get('categories') or [])} categories"
        ours = f"{sim[1]}, {ours}" if sim else ours
        ours += f", clouds: {d['clouds']}" if d.get("clouds") else ""
        theirs = f"{pd.get('num_objects', '?')} objects, {pd.get('num_categories', '?')} categories"
        theirs += f", clouds: {pd['clouds']}" if pd.get("clouds") else ""
        diffs.append(f"dataset {name} vs the paper's {key}: ours {ours}; paper {theirs}")
    hw = paper.data.get("hardware", {})
    ours_hw = "; ".join(dict.fromkeys(str(m.get("device_name", "unknown")) for m in metas))
    diffs.append(f"hardware: ours {ours_hw}; paper {hw.get('cpu', '?')} with {hw.get('gpu', '?')}")
    protocols: dict[str, list[str]] = {}
    for row in rows:
        ref = paper.data.get({"II": "table_ii", "III": "table_iii"}.get(row.table, ""), {}).get("protocol", {})
        st = row.stats
        if ref and (ref.get("repetitions") not in (None, st["repetitions"]) or ref.get("folds") not in st["folds"]):
            theirs = (f"{ref['repetitions']} repetition(s) x {ref.get('folds')} folds" if ref.get("repetitions")
                      else f"{ref.get('folds')} folds, {ref.get('note', 'repetitions not stated')}")
            key = (f"protocol, Table {row.table}: ours {st['repetitions']} repetition(s) x "
                   f"{'/'.join(map(str, st['folds']))} folds; paper {theirs}")
            protocols.setdefault(key, []).append(row.label.split(", ", 1)[1])
        if not st["complete"]:
            diffs.append(f"{row.label}: {row.status()}")
    diffs += [f"{k} ({'; '.join(v)})" for k, v in protocols.items()]
    by_note: dict[str, list[str]] = {}                   # one line per distinct note, naming its runs
    for r in runs:
        notes = r.get("notes") or r.get("deviations")
        for note in [notes] if isinstance(notes, str) else (notes or []):
            by_note.setdefault(note, []).append(str(r.get("name", Path(r["run_dir"]).name)))
    diffs += [note if len(names) == len(runs) else f"{note} ({', '.join(names)})" for note, names in by_note.items()]
    doc.ul(diffs)


def _ours_params(run: dict) -> dict:
    p = run.get("params") or {}
    slabs = f"{p['k_data']}/{p['k_test']}" if "k_data" in p and "k_test" in p else None
    return {"w_g": p.get("image_size"), "slabs": slabs, "K_vv": p.get("num_views")}


def _table2(doc: Doc, rows: list[Row], paper: Paper) -> None:
    t2 = paper.data.get("table_ii", {})
    mine = [r for r in rows if r.table == "II"]
    doc.h(2, "Table II: parameter sets")
    if not mine:
        doc.p("No Table II run.")
        return
    doc.p(f"Paper: {t2.get('title', 'Table II')} ({t2.get('source', '')}). Accuracies in %, Δ = ours − paper; "
          "time per cloud in s (ours: median over clouds). Paper values are shown only for the paper's dataset.")
    header = ["PS", "w_g", "slabs G^S/G^T", "K_vv", "variant", "Cat. ours", "Cat. paper", "Δ Cat.",
              "Segm. ours", "Segm. paper", "Δ Segm.", "Time ours", "Time paper", "status"]
    variants: dict[str, list[Row]] = {}
    for r in mine:
        variants.setdefault(f"{r.method} · {r.variant_label}", []).append(r)
    body = []
    main_variant = max(variants, key=lambda k: len(variants[k]))
    for label, vrows in variants.items():
        by_ps = {r.params_label.lower(): r for r in vrows}
        names = [p["params"] for p in t2.get("rows", [])]
        names += [r.params_label for r in vrows if r.params_label.lower() not in {n.lower() for n in names}]
        for ps in names:
            row = by_ps.get(ps.lower())
            ref = (paper.table2(row.dataset, row.params) if row else
                   paper.table2(vrows[0].dataset, ps))
            paper_p = {} if ref is None else {"w_g": ref.get("w_g"), "K_vv": ref.get("K_vv"),
                                              "slabs": f"{ref.get('slabs_dataset')}/{ref.get('slabs_test')}"}
            ours_p = _ours_params(row.runs[0]) if row else paper_p

            def cell(k, ours_p=ours_p, paper_p=paper_p):
                o, q = ours_p.get(k), paper_p.get(k)
                if o is None:
                    return _NA if q is None else str(q)
                return f"{o} (paper {q})" if q is not None and str(o) != str(q) else str(o)

            if row is None:
                if ref is None or label != main_variant:    # "not run" rows only for the main variant
                    continue
                body.append([ps, cell("w_g"), cell("slabs"), cell("K_vv"), label, "not run", fmt_acc(ref["cat_acc"]),
                             _NA, "not run", fmt_acc(ref["seg_acc"]), _NA, "not run", fmt_time(ref.get("time_s")),
                             "not run"])
                continue
            st = row.stats
            pc, ps_, pt = (ref or {}).get("cat_acc"), (ref or {}).get("seg_acc"), (ref or {}).get("time_s")
            body.append([ps, cell("w_g"), cell("slabs"), cell("K_vv"), label,
                         fmt_acc(st["cat_acc"], st["cat_acc_std"]), fmt_acc(pc), fmt_diff(st["cat_acc"], pc),
                         fmt_acc(st["seg_acc"], st["seg_acc_std"]), fmt_acc(ps_), fmt_diff(st["seg_acc"], ps_),
                         fmt_time(st["time_per_cloud_s"]), fmt_time(pt), row.status()])
    doc.table(header, body)


def _table3(doc: Doc, rows: list[Row], paper: Paper) -> None:
    t3 = paper.data.get("table_iii", {})
    mine = [r for r in rows if r.table == "III"]
    doc.h(2, "Table III: BiSH-PA against PointNet")
    if not mine:
        doc.p("No Table III run.")
        return
    proto = t3.get("protocol", {})
    doc.p(f"Paper: {t3.get('title', 'Table III')} ({t3.get('source', '')}); paper protocol: "
          f"{proto.get('repetitions', '?')} repetitions x {proto.get('folds', '?')} folds, averaged. "
          "Ours: mean ± std over repetitions; Δ = ours − paper.")
    methods = list(t3.get("methods", []))
    methods += [m for m in dict.fromkeys(r.method for r in mine) if m not in methods]
    datasets = list(dict.fromkeys(r.dataset["name"] for r in mine))
    for dname in datasets:
        drows = [r for r in mine if r.dataset["name"] == dname]
        key = paper.dataset_key(drows[0].dataset)
        sim = SIMULATED.get(str(drows[0].dataset.get("source") or "").lower())
        if sim is not None:
            doc.h(3, f"{dname}: {sim[1]}" + (f"; paper: {key} (real scans)" if key else ""))
            doc.p(f"Our {dname} is a stand-in built by `bishtorch rd-build` (procedural objects of the paper's "
                  f"{key or 'RD'} composition, simulated scans, TSDF fusion), not the paper's data: the paper's "
                  "numbers are shown for orientation, they were measured on its real scans.")
        else:
            doc.h(3, f"{dname}" + (f" (paper: {key})" if key else " (no counterpart in the paper)"))
        cols: list[tuple[str, str, Row | None]] = []
        for m in methods:
            mrows = [r for r in drows if r.method == m]
            for r in mrows:
                extra = " · ".join(str(r.variant[k]) for k in _VARIANT if r.variant[k])
                cols.append((m if len(mrows) == 1 else f"{m} ({extra})", m, r))
            if not mrows:
                cols.append((m, m, None))
        lines: dict[str, list[str]] = {k: [] for k in (
            "Cat. (%) ours", "Cat. (%) paper", "Δ Cat.", "Segm. (%) ours", "Segm. (%) paper", "Δ Segm.",
            "repetitions x folds", "time per cloud (s)", "clouds", "status")}
        for _, m, r in cols:
            ref = paper.table3(drows[0].dataset, m)
            pc, psg = (ref or {}).get("cat_acc"), (ref or {}).get("seg_acc")
            if r is None:
                vals = ["not run", fmt_acc(pc), _NA, "not run", fmt_acc(psg), _NA, _NA, _NA, _NA, "not run"]
            else:
                st = r.stats
                vals = [fmt_acc(st["cat_acc"], st["cat_acc_std"]), fmt_acc(pc), fmt_diff(st["cat_acc"], pc),
                        fmt_acc(st["seg_acc"], st["seg_acc_std"]), fmt_acc(psg), fmt_diff(st["seg_acc"], psg),
                        f"{st['repetitions']} x {'/'.join(map(str, st['folds']))}",
                        fmt_time(st["time_per_cloud_s"]), str(st["n_clouds"]), r.status()]
            for k, v in zip(lines, vals, strict=True):
                lines[k].append(v)
        doc.table(["", *(c[0] for c in cols)], [[k, *v] for k, v in lines.items()])


def completeness_stats(row: Row) -> dict:
    """A completeness row's pooled extras: objects not observed (summed), mean views kept and used (weighted by
    clouds), filter fallbacks (summed)."""
    cs = [(s["completeness"], s["n_clouds"]) for s in row.summaries if isinstance(s.get("completeness"), dict)]
    out = {"not_observed": sum(c.get("not_observed") or 0 for c, _ in cs),
           "filter_fallbacks": sum(c.get("filter_fallbacks") or 0 for c, _ in cs)}
    for k in ("views_kept_mean", "views_used_mean"):
        vw = [(c[k], n) for c, n in cs if _num(c.get(k)) and n]
        out[k] = float(np.average([v for v, _ in vw], weights=[n for _, n in vw])) if vw else None
    return out


def _num_views(row: Row):
    return (row.runs[0].get("params") or {}).get("num_views")


def _completeness_groups(rows: list[Row]) -> dict[str, list[Row]]:
    """Completeness rows grouped by everything but the scan level and filter (one plot / table each)."""
    groups: dict[str, list[Row]] = {}
    for r in rows:
        if r.scan:
            label = " · ".join([r.method, *([r.params_label] if r.params_label != _NA else []), r.dataset["name"],
                                *(str(r.variant[k]) for k in _VARIANT if r.variant[k])])
            groups.setdefault(label, []).append(r)
    for g in groups.values():
        g.sort(key=lambda r: (bool(r.scan.get("view_filter")), r.scan.get("test_fraction") or 0.0))
    return groups


def _paper_fig11(paper: Paper) -> dict | None:
    """The paper's Fig. 11 values from the numbers file (``fig_11``: ``measure``, ``rows`` of ``completeness``,
    ``view_filter``, ``value``), or ``None`` when it has none."""
    f = paper.data.get("fig_11")
    if not isinstance(f, dict) or not f.get("rows"):
        return None
    return f


def fig_completeness(rows: list[Row], title: str, paper_fig: dict | None = None) -> bytes:
    """Seg. and cat. accuracy against scan completeness, filter on / off (error bars: std over repetitions); the
    paper's Fig. 11 values in a third panel when given."""
    n = 3 if paper_fig else 2
    fig = Figure(figsize=(4.2 * n, 3.4))
    panels = [("seg_acc", "segmentation accuracy (%)"), ("cat_acc", "categorization accuracy (%)")]
    for j, (m, ylabel) in enumerate(panels):
        ax = fig.add_subplot(1, n, j + 1)
        for k, flt in enumerate((False, True)):
            mine = [r for r in rows if bool(r.scan.get("view_filter")) == flt and r.scan.get("test_fraction")]
            pts = [(100 * r.scan["test_fraction"], r.stats[m], r.stats[m + "_std"] or 0.0) for r in mine
                   if r.stats[m] is not None]
            if pts:
                x, y, e = map(np.asarray, zip(*pts, strict=True))
                ax.errorbar(x + 1.5 * (k - 0.5), y, yerr=e, marker="o", capsize=3, color=_colour(k),  # side by side
                            label=f"viewpoint filter {'on' if flt else 'off'}")
        ax.set_xlabel("scan completeness (%)")
        ax.set_ylabel(ylabel)
        ax.set_xticks([25, 50, 75, 100])
        ax.set_xlim(15, 110)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if paper_fig:
        ax = fig.add_subplot(1, n, 3)
        for k, flt in enumerate((False, True)):
            pts = sorted((100 * float(r["completeness"]), float(r["value"])) for r in paper_fig["rows"]
                         if bool(r.get("view_filter")) == flt and _num(r.get("value")))
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(x, y, marker="s", ls="--", color=_colour(k), label=f"filter {'on' if flt else 'off'}")
        ax.set_xlabel("scan completeness (%)")
        ax.set_ylabel(str(paper_fig.get("measure", "value")))
        ax.set_xticks([25, 50, 75, 100])
        ax.set_title(f"paper, {paper_fig.get('source', 'Fig. 11')}", fontsize=8)
        ax.legend(fontsize=7)
    fig.subplots_adjust(wspace=0.35)
    fig.suptitle(title, fontsize=9)
    return _png(fig)


def _completeness(doc: Doc, rows: list[Row], paper: Paper, figure) -> None:
    groups = _completeness_groups(rows)
    if not groups:
        return
    doc.h(2, COMPLETENESS_TITLE)
    doc.p("Completeness protocol (`bishtorch evaluate experiment=rd_completeness`): the bank is built from the "
          "training objects' full clouds; each test object is its cloud fused from the first 25 / 50 / 75 / 100 % "
          "of the scan path, categorized and segmented on all virtual views (filter off) or on the views the "
          "viewpoint-aware filter accepts for that level's scan poses and that scene's fused map (filter on). "
          "Accuracies in %, mean ± std over repetitions, over the objects observed at that level.")
    pf = _paper_fig11(paper)
    if pf is None:
        doc.p("The paper's Fig. 11 (successful grasps in simulation against scan completeness, filter on / off) "
              "measures grasp success, not segmentation accuracy, and `experiments/paper_results.json` holds no "
              "numbers for it, so no paper values are shown beside ours.")
    for label, grp in groups.items():
        sims = {SIMULATED[s][1] for s in (str(r.dataset.get("source") or "").lower() for r in grp) if s in SIMULATED}
        if sims:
            doc.p(f"{label}: dataset {', '.join(sorted(sims))}.")
        nv = _num_views(grp[0])
        body = []
        for r in grp:
            st, cs = r.stats, completeness_stats(r)
            f = r.scan.get("test_fraction")
            kept = f"{cs['views_kept_mean']:.1f}" if _num(cs["views_kept_mean"]) else _NA
            body.append([_NA if f is None else f"{100 * f:g} %", "on" if r.scan.get("view_filter") else "off",
                         fmt_acc(st["cat_acc"], st["cat_acc_std"]), fmt_acc(st["seg_acc"], st["seg_acc_std"]),
                         kept + (f" / {nv}" if nv else ""), str(cs["not_observed"]), str(cs["filter_fallbacks"]),
                         fmt_time(st["time_per_cloud_s"]),
                         f"{st['repetitions']} x {'/'.join(map(str, st['folds']))}", str(st["n_clouds"]),
                         r.status()])
        doc.table(["scan completeness", "viewpoint filter", "Cat. (%)", "Segm. (%)", "views kept (mean)",
                   "not observed", "filter fallbacks", "time per cloud (s)", "repetitions x folds", "clouds",
                   "status"], body)
        slug = re.sub(r"[^A-Za-z0-9]+", "-", label).strip("-").lower()
        doc.images([figure(f"figures/completeness_{slug}.png", fig_completeness(grp, label, pf),
                           f"{COMPLETENESS_TITLE}, {label}" + (f"; right: the paper's {pf.get('source', 'Fig. 11')}"
                                                                if pf else ""))])
    if pf is not None:
        doc.p(f"Paper, {pf.get('source', 'Fig. 11')}: {pf.get('title', '')} ({pf.get('measure', '')}); not the same "
              "measure as our accuracies.")
        doc.table(["scan completeness", "viewpoint filter", str(pf.get("measure", "value"))],
                  [[f"{100 * float(r['completeness']):g} %", "on" if r.get("view_filter") else "off",
                    str(r.get("value"))] for r in pf["rows"]])


def _all_rows(doc: Doc, results: list[dict]) -> None:
    doc.h(2, "All rows")
    doc.table(["table", "dataset", "method", "params", "mode", "fusion", "categorize", "orientation", "scan",
               "Cat. (%)", "Segm. (%)", "time (s)", "clouds", "status", "device"],
              [[r["table"], r["dataset"], r["method"], r["params"] if isinstance(r["params"], str) else
                json.dumps(r["params"]), *(str(r.get(k) or _NA) for k in _VARIANT),
                _scan_label(r.get("scan") or {}) or _NA, fmt_acc(r["cat_acc"]),
                fmt_acc(r["seg_acc"]), fmt_time(r["time_per_cloud_s"]), str(r["n_clouds"]), r["status"],
                r["device"]] for r in results])


def _is_main(row: Row) -> bool:
    """Rows that get a confusion matrix and example pictures: Table III rows and Pi1 (or unnamed) parameter sets."""
    if row.scan:
        return False                       # the completeness rows have their own section
    return row.table != "II" or not isinstance(row.params, str) or row.params.lower() == "pi1"


def _trials(doc: "Doc", path: str | Path, paper: "Paper", figure) -> None:
    """Fig. 11, Fig. 12 and Table IV from a trials summary (:mod:`bishtorch.eval.report_trials`)."""
    import tempfile

    from bishtorch.eval import report_trials as rt

    s = rt.load_summary(Path(path))
    doc.h(2, "Grasping trials (Fig. 11, Fig. 12, Table IV)")
    parts = ", ".join(f"{c}: {p}" for c, p in s.get("parts", {}).items())
    doc.p(f"Simulated tabletop scenes (not the paper's robot): {s['trials']} tasks, each at "
          f"{', '.join(s['levels'])} % of the scan path with the viewpoint-aware filter on and off; parts {parts}; "
          f"bank: {'; '.join(s.get('bank_source', []))}. A task succeeds when the closing region of the chosen "
          f"grasp holds ground-truth points of the part on an object of the category (the paper's criterion); "
          f"a failure counts under its first cause. From `{_rel(str(path))}`."
          + ("" if "setup" not in s else
             f" Camera {s['setup']['camera']} px, {s['setup']['scan_poses']} scan poses, R_octree "
             f"{100 * s['setup']['r_octree_m']:g} cm, up to {s['setup']['max_grasps']} candidates tried in score "
             "order (each also turned half a turn about its approach)."))
    rows = [[setting, *(str(s["successes"][key][lv]) for lv in s["levels"])]
            for key, setting in rt.SETTINGS if key in s["successes"]]
    doc.table([f"successes (of {s['trials']})", *(f"{lv} %" for lv in s["levels"])], rows)
    with tempfile.TemporaryDirectory() as tmp:
        f11 = rt.plot_fig11(s, Path(tmp) / "fig11.png", paper.data).read_bytes()
        f12 = rt.plot_fig12(s, Path(tmp) / "fig12.png", paper.data).read_bytes()
    doc.images([figure("figures/trials_fig11.png", f11, "Successful grasps vs scan completeness (Fig. 11)"),
                figure("figures/trials_fig12.png", f12, "Failures by first cause (Fig. 12)")])
    header, t4, note = rt.table_iv_rows(s, paper.data)
    doc.p("Table IV: time per phase. " + note)
    doc.table(header, t4)


def write_report(run_dirs: Sequence[str | Path], out_dir: str | Path = DEFAULT_OUT,
                 paper_path: str | Path = DEFAULT_PAPER, title: str = DEFAULT_TITLE,
                 examples_per_category: int = 2, log: Callable[[str], None] | None = print,
                 trials: str | Path | None = None) -> list[Path]:
    """Write the report of ``run_dirs`` (run folders, or folders / globs holding them) into ``out_dir``.

    ``trials``: a grasping-trials ``summary.json`` (:mod:`bishtorch.eval.trials`) for Fig. 11, Fig. 12 and Table IV.

    PNG files left in ``out_dir/figures`` by a previous report are removed first. Summaries are read from each
    run's ``summary.json`` or (re)computed and written there (:func:`bishtorch.eval.summary.load_run`).

    Returns:
        the files written (one ``log`` line each).

    Raises:
        FileNotFoundError: no run folder found.
        RunFormatError: a malformed ``run.json`` or fold file (the message names the file and field).
    """
    out_dir = Path(out_dir)
    paper = Paper(read_json(paper_path))
    runs = [load_run(d) for d in find_runs(run_dirs)]
    if not runs:
        raise FileNotFoundError("no run folder found")
    rows = group_runs(runs)
    written: list[Path] = []

    def emit(path: Path) -> Path:
        written.append(path)
        if log is not None:
            log(f"wrote {_rel(path)}")
        return path

    fig_dir = out_dir / "figures"
    for old in [*fig_dir.glob("*.png"), *(fig_dir / "examples").rglob("*.png")]:
        old.unlink()  # figures of a previous report
    results = _results_rows(rows, paper)

    def figure(rel: str, png: bytes, caption: str, embed: bool = True) -> Image:
        emit(_write_bytes(out_dir / rel, png))
        return Image(rel, png, caption, embed)

    doc = Doc()
    doc.h(1, title)
    _header(doc, rows, runs, paper)
    _table2(doc, rows, paper)
    _table3(doc, rows, paper)
    _completeness(doc, rows, paper, figure)
    _all_rows(doc, results)

    doc.h(2, "Per-category accuracy")
    doc.images([figure(f"figures/per_category_{r.slug}.png", fig_per_category(r),
                       f"{r.label}: categorization and "
                       f"segmentation accuracy per category") for r in rows if r.per_category() and not r.scan])
    doc.h(2, "Confusion matrices")
    doc.p("Rows: true category, columns: predicted; counts summed over repetitions.")
    doc.images([figure(f"figures/confusion_{r.slug}.png", fig_confusion(r),
                       f"Confusion, {r.label}")
                for r in rows if _is_main(r) and r.stats["n_clouds"]])
    doc.h(2, "Time per cloud")
    timed = [r for r in rows if r.table == "II" and r.stats["stage_means"]]
    timed = timed or [r for r in rows if r.stats["stage_means"]]
    if timed:
        hw = paper.data.get("hardware", {})
        ours_hw = "; ".join(dict.fromkeys(d for r in timed for d in r.devices()))
        doc.p("Bars: mean time of each stage (their sum is the mean time per cloud); dot: median time per cloud; "
              f"hatched: the paper's time per cloud (Table II). Ours on: {ours_hw}; the paper's on "
              f"{hw.get('cpu', '?')} with {hw.get('gpu', '?')}.")
        doc.images([figure("figures/time_per_cloud.png", fig_times(timed, paper), "Time per cloud, ours vs paper")])
    t4 = paper.data.get("table_iv", {})
    t4_rows = [r for r in t4.get("rows", []) if "BiSH-PA" in r.get("phase", "")]
    for r in t4_rows:
        doc.p(f"Paper, {t4.get('source', 'Table IV')}: {r['phase']} {fmt_time(r['mean_s'])} ± "
              f"{fmt_time(r['std_s'])} s ({t4.get('title', '')}).")

    if trials is not None:
        _trials(doc, trials, paper, figure)

    if examples_per_category > 0:
        ex_images = []
        for r in rows:
            if not _is_main(r):
                continue
            for cat, exs in _load_examples(r, examples_per_category).items():
                ex_images.append(figure(
                    f"figures/examples/{r.slug}/{re.sub(r'[^A-Za-z0-9]+', '-', cat)}.png", fig_examples(exs),
                    f"{r.label}, {cat}: ground truth | ours", embed=False))
        if ex_images:
            doc.h(2, "Segmented examples")
            doc.p(f"Ground truth beside our final labels. Linked, not embedded: {EXAMPLES_NOTE} "
                  "(`figures/examples/`).")
            doc.images(ex_images)

    doc.h(2, "Runs")
    doc.table(["run", "table", "method", "params", "status", "folds", "wall (s)", "device", "started (UTC)"],
              [[_rel(r["run_dir"]), r["table"], r["method"], _params_label(_params_name(r)), str(r.get("status", "?")),
                f"{r['summary']['folds_done']}/{r['summary']['folds_expected']}"
                + ("" if r["summary"]["complete"] else " (partial)"),
                fmt_time(r.get("wall_s")), str((r.get("meta") or {}).get("device_name", "?")),
                str((r.get("meta") or {}).get("time_utc", "?"))] for r in runs])

    emit(write_json(out_dir / "results.json", results))
    emit(_write_bytes(out_dir / "report.md", doc.markdown().encode()))
    emit(_write_bytes(out_dir / "report.html", doc.html(title).encode()))
    return written

