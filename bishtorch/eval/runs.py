"""One evaluation run (``bishtorch evaluate``): the run folder ``<out_root>/<experiment_name>/<name>/`` with
``run.json`` (the resolved config, commit, versions, device and status; a rerun resumes it, a folder holding a run
with other settings is refused), the fold files of :func:`~bishtorch.eval.protocol.run_cross_validation` and the
summary (:func:`~bishtorch.eval.summary.write_summary`)."""

import time
from pathlib import Path

from bishtorch.config.convert import ConfigError
from bishtorch.data.dataset import ObjectDataset
from bishtorch.device import resolve_device, set_cpu_threads
from bishtorch.eval.protocol import RUN_FORMAT, run_cross_validation
from bishtorch.eval.summary import write_summary
from bishtorch.pipeline.views import view_rotations
from bishtorch.provenance import metadata, read_json, write_json
from bishtorch.task.bank import segmenter_cfg

__all__ = ["describe", "run_evaluation"]

_PAPER_SETTINGS = {"top_k": 1, "yaw_search_deg": [], "k_proto": 2}     # recorded in run.json where a run differs


def describe(cfg, dataset) -> dict:
    """The run's identity as stored in ``run.json`` (besides config, meta and status)."""
    protocol = {"folds": cfg.protocol.folds, "repetitions": cfg.protocol.repetitions,
                "seeds": [cfg.protocol.seed + r for r in range(cfg.protocol.repetitions)]}
    if cfg.protocol.completeness:              # only then: runs without the options keep their run.json as before
        protocol |= {"test_fraction": cfg.protocol.test_fraction, "view_filter": cfg.protocol.view_filter,
                     "bank_fraction": getattr(dataset, "fraction", None)}
    if cfg.protocol.yaw_deg:                   # likewise: only runs with turned test clouds record it
        protocol["yaw_deg"] = cfg.protocol.yaw_deg
    got = {"top_k": cfg.bish.top_k, "yaw_search_deg": list(cfg.bish.yaw_search_deg), "k_proto": cfg.bank.k_proto}
    extras = {k: v for k, v in got.items() if v != _PAPER_SETTINGS[k]}
    return {
        **({"beyond_paper": extras} if extras else {}),      # only then: other runs keep their run.json as before
        "experiment": cfg.experiment_name, "table": cfg.table, "name": cfg.name,
        "dataset": {"name": cfg.data.name, "source": cfg.data.source, "categories": dataset.categories,
                    "num_objects": len(dataset), "clouds": _cloud_description(cfg)},
        "method": "BiSH-PA", "mode": cfg.bish.mode, "fusion": cfg.bish.fusion, "categorize": cfg.bish.categorize,
        "orientation": cfg.data.orientation.replace("_", " "),
        "params": {"name": cfg.params.name, "image_size": cfg.render.image_size, "k_data": cfg.bank.k_data,
                   "k_test": cfg.bish.k_test, "num_views": _num_views(cfg), "views": cfg.views.kind},
        "notes": _notes(cfg, dataset),
        "protocol": protocol,
    }


def run_evaluation(cfg, config: dict, run_dir: Path) -> dict:
    """Run (or resume) one evaluation job with run settings ``cfg`` (:class:`bishtorch.cli.settings.EvalCfg`: data,
    the segmenter's parts, params, protocol, ...; ``config`` its resolved mapping, recorded in ``run.json``) into
    ``run_dir``; returns the summary.

    Raises:
        ConfigError: ``run_dir`` holds a run with other settings.
    """

    if cfg.threads:
        set_cpu_threads(cfg.threads)
    device = resolve_device(cfg.device)
    run_json = run_dir / "run.json"
    if run_json.is_file():
        old = read_json(run_json)
        if old.get("config") != config:
            a, b = _flat(old.get("config", {})), _flat(config)
            diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
            raise ConfigError(f"{run_json}: this folder holds a run with other settings (differs in {diff}); "
                              f"choose another name= or out_root=, or delete the folder")
    dataset = ObjectDataset.from_cfg(cfg.data, progress=cfg.progress)
    head = {"format": RUN_FORMAT, **describe(cfg, dataset), "config": config}
    t0 = time.perf_counter()
    write_json(run_json, {**head, "meta": metadata(device), "status": "running", "wall_s": None})
    seg_cfg = segmenter_cfg(cfg)
    try:
        run_cross_validation(dataset, seg_cfg, cfg.protocol, run_dir, device, cfg.progress)
    except BaseException:
        write_json(run_json, {**head, "meta": metadata(device), "status": "failed",
                              "wall_s": time.perf_counter() - t0})
        raise
    summary = read_json(write_summary(run_dir))
    status = "complete" if summary["complete"] else "partial"
    write_json(run_json, {**head, "meta": metadata(device), "status": status, "wall_s": time.perf_counter() - t0})
    return summary


def _notes(cfg, dataset) -> list[str]:
    """What differs from the paper's setting, for the report."""
    notes = []
    if cfg.data.source == "rd_sim":
        notes.append(f"{len(dataset)} objects of the simulated RD-like dataset ({_rd_counts(dataset)}): procedural "
                     "objects scanned in simulation, not the paper's real scans of RD")
        if getattr(dataset, "missing", None):
            notes.append(f"not observed at scan completeness {cfg.data.rd_fraction:g}, left out: "
                         f"{', '.join(dataset.missing)}")
    if cfg.protocol.completeness:
        frac = cfg.protocol.test_fraction if cfg.protocol.test_fraction is not None else cfg.data.rd_fraction
        notes.append(f"completeness protocol: bank from the clouds at scan completeness {cfg.data.rd_fraction:g}, "
                     f"test clouds at {frac:g}, viewpoint-aware filter {'on' if cfg.protocol.view_filter else 'off'}")
    if cfg.data.source == "psb":
        notes.append(f"PSB {cfg.data.name}: {len(dataset)} models of {len(dataset.categories)} categories "
                     f"({', '.join(dataset.categories)}); the paper used 285 models of 15 unnamed categories")
    if cfg.views.kind != "grid":
        notes.append(f"{_num_views(cfg)} virtual views on a Fibonacci sphere (the released code has only its "
                     "40-view grid; the paper does not say how its 24 and 60 views were placed)")
    elif _num_views(cfg) != 40:
        notes.append(f"{_num_views(cfg)} virtual views on a grid with the released 40-view grid's rule (one "
                     "angular step in elevation and azimuth, poles included: 60 degrees gives 24 views, 36 degrees "
                     "60); the paper does not say how its 24 and 60 views were placed")
    if cfg.protocol.yaw_deg:
        notes.append(f"pose robustness: every test cloud turned {cfg.protocol.yaw_deg:g} degrees about the vertical "
                     "axis, the bank unchanged (not in the paper)")
    if cfg.bish.yaw_search_deg:
        notes.append(f"yaw search: each test cloud rendered at the turns {list(cfg.bish.yaw_search_deg)} degrees, "
                     "the best-scoring kept (not in the paper)")
    if cfg.bish.mode == "clean":
        notes.append("clean mode: the released code's quirks fixed (bish_spec.md section 11)")
    if cfg.data.orientation != "as_distributed":
        notes.append("clouds rotated into their principal axes before everything (not in the paper)")
    return notes


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def _num_views(cfg) -> int:
    return int(view_rotations(cfg.views).shape[0])


def _rd_counts(dataset) -> str:
    cats = dataset.object_categories
    return ", ".join(f"{cats.count(c)} {c}" for c in dict.fromkeys(cats))


def _cloud_description(cfg) -> str:
    if cfg.data.source == "rd_sim":
        return (f"simulated RD-like scans (not the paper's real scans): Astra-S-like depth with noise along the scan "
                f"path, TSDF-fused, clustered; scan completeness {cfg.data.rd_fraction:g}")
    s = cfg.data.surfels
    if s.method == "vertices":
        return f"every mesh vertex a surfel (vertex normal, radius {100 * s.radius_m:g} cm)"
    return f"{s.num_points} area-weighted surface samples per mesh (radius rule {s.radius_rule})"
