"""``bishtorch evaluate [overrides]``: cross-validated BiSH-PA runs (paper Tables II and III), Hydra at the edge.

A real Hydra application (``configs/evaluate.yaml``), so ``-m`` sweeps, ``experiment=...`` files and launchers
(joblib locally, submitit on SLURM) work as usual. Each job writes its run folder
``<out_root>/<experiment_name>/<name>/`` (see :mod:`bishtorch.eval.protocol`); running the same command again
resumes it. ``run.json`` records the resolved config, commit, versions, device and status.
"""

import sys
import time
from pathlib import Path

from bishtorch.cli.hydra_compose import CONFIG_DIR
from bishtorch.cli.settings import EvalCfg
from bishtorch.config.convert import ConfigError, build

USAGE = """usage: bishtorch evaluate [key=value ...] [-m]
  bishtorch evaluate                                   PSB 15 categories, Pi1, fidelity, 4-fold CV
  bishtorch evaluate experiment=paper_table2           Table II (Pi1..Pi5, multirun, 2 jobs at a time)
  bishtorch evaluate experiment=paper_table3           Table III, BiSH-PA column (10 x 4-fold CV)
  bishtorch evaluate mode=clean bish.fusion=graphcut   variants; data=psb (all 19 categories)
  bishtorch evaluate data=rd_sim                       the simulated RD-like dataset (build it: bishtorch rd-build)
  bishtorch evaluate experiment=rd_table3              Table III, BiSH-PA on simulated RD-like, 10 x 4-fold CV
  bishtorch evaluate experiment=rd_completeness        accuracy vs scan completeness, viewpoint filter on / off
Hydra's own options (--cfg job, --help, -m, hydra/launcher=...) work as for any Hydra app."""


def describe(cfg: EvalCfg, dataset) -> dict:
    """The run's identity as stored in ``run.json`` (besides config, meta and status)."""
    protocol = {"folds": cfg.protocol.folds, "repetitions": cfg.protocol.repetitions,
                "seeds": [cfg.protocol.seed + r for r in range(cfg.protocol.repetitions)]}
    if cfg.protocol.completeness:              # only then: runs without the options keep their run.json as before
        protocol |= {"test_fraction": cfg.protocol.test_fraction, "view_filter": cfg.protocol.view_filter,
                     "bank_fraction": getattr(dataset, "fraction", None)}
    return {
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


def run(cfg: EvalCfg, config: dict, run_dir: Path) -> dict:
    """Run (or resume) one evaluation job into ``run_dir``; returns the summary."""

    from bishtorch.data.dataset import ObjectDataset
    from bishtorch.device import resolve_device, set_cpu_threads
    from bishtorch.eval.protocol import RUN_FORMAT, run_cross_validation
    from bishtorch.eval.summary import write_summary
    from bishtorch.pipeline.segmenter import SegmenterCfg
    from bishtorch.provenance import metadata, read_json, write_json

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
    seg_cfg = SegmenterCfg(cfg.views, cfg.render, cfg.bank, cfg.bish)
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


def _notes(cfg: EvalCfg, dataset) -> list[str]:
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


def _num_views(cfg: EvalCfg) -> int:
    from bishtorch.pipeline.views import view_rotations

    return int(view_rotations(cfg.views).shape[0])


def _rd_counts(dataset) -> str:
    cats = dataset.object_categories
    return ", ".join(f"{cats.count(c)} {c}" for c in dict.fromkeys(cats))


def _cloud_description(cfg: EvalCfg) -> str:
    if cfg.data.source == "rd_sim":
        return (f"simulated RD-like scans (not the paper's real scans): Astra-S-like depth with noise along the scan "
                f"path, TSDF-fused, clustered; scan completeness {cfg.data.rd_fraction:g}")
    s = cfg.data.surfels
    if s.method == "vertices":
        return f"every mesh vertex a surfel (vertex normal, radius {100 * s.radius_m:g} cm)"
    return f"{s.num_points} area-weighted surface samples per mesh (radius rule {s.radius_rule})"


def _print_summary(cfg: EvalCfg, run_dir: Path, summary: dict) -> None:
    t = summary["time_per_cloud_s"]["median"]
    print(f"{cfg.experiment_name}/{cfg.name}: categorization {summary['cat_acc']:.2f} %, segmentation "
          f"{summary['seg_acc']:.2f} %, {t:.2f} s per cloud (median), {summary['n_clouds']} test clouds"
          f"{'' if summary['complete'] else ' (PARTIAL)'} -> {run_dir}")


def main(argv: list[str]) -> int:
    if argv and argv[0] in ("-h", "--usage"):
        print(USAGE)
        return 0
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    @hydra.main(config_path=str(CONFIG_DIR), config_name="evaluate", version_base="1.3")
    def app(dcfg) -> float:
        config = OmegaConf.to_container(dcfg, resolve=True)
        try:
            cfg = build(EvalCfg, config)
        except ConfigError as e:
            print(f"bishtorch evaluate: {e}", file=sys.stderr)
            raise SystemExit(2) from None
        run_dir = Path(HydraConfig.get().runtime.output_dir)
        try:
            summary = run(cfg, config, run_dir)
        except ConfigError as e:
            print(f"bishtorch evaluate: {e}", file=sys.stderr)
            raise SystemExit(2) from None
        _print_summary(cfg, run_dir, summary)
        return float(summary["cat_acc"])

    saved = sys.argv
    sys.argv = ["bishtorch evaluate", *argv]
    try:
        app()
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = saved
    return 0
