"""``bishtorch evaluate [overrides]``: cross-validated BiSH-PA runs (paper Tables II and III), Hydra at the edge.

A real Hydra application (``configs/evaluate.yaml``), so ``-m`` sweeps, ``experiment=...`` files and launchers
(joblib locally, submitit on SLURM) work as usual. Each job writes its run folder
``<out_root>/<experiment_name>/<name>/`` (see :mod:`bishtorch.eval.protocol`); running the same command again
resumes it. ``run.json`` records the resolved config, commit, versions, device and status.
"""

import sys
from pathlib import Path

from bishtorch.cli.common import debug, fail, is_input_error
from bishtorch.cli.hydra_compose import CONFIG_DIR, compose
from bishtorch.cli.settings import EvalCfg
from bishtorch.config.convert import build

PROG = "bishtorch evaluate"

USAGE = """usage: bishtorch evaluate [key=value ...] [-m]
  bishtorch evaluate                                   PSB 15 categories, Pi1, fidelity, 4-fold CV
  bishtorch evaluate experiment=paper_table2           Table II (Pi1..Pi5, multirun, 2 jobs at a time)
  bishtorch evaluate experiment=paper_table3           Table III, BiSH-PA column (10 x 4-fold CV)
  bishtorch evaluate mode=clean bish.fusion=graphcut   variants; data=psb (all 19 categories)
  bishtorch evaluate data=rd_sim                       the simulated RD-like dataset (build it: bishtorch rd-build)
  bishtorch evaluate experiment=rd_table3              Table III, BiSH-PA on simulated RD-like, 10 x 4-fold CV
  bishtorch evaluate experiment=rd_completeness        accuracy vs scan completeness, viewpoint filter on / off
Hydra's own options (--cfg job, --help, -m, hydra/launcher=...) work as for any Hydra app."""


def _print_summary(cfg: EvalCfg, run_dir: Path, summary: dict) -> None:
    t = summary["time_per_cloud_s"]["median"]
    print(f"{cfg.experiment_name}/{cfg.name}: categorization {summary['cat_acc']:.2f} %, segmentation "
          f"{summary['seg_acc']:.2f} %, {t:.2f} s per cloud (median), {summary['n_clouds']} test clouds"
          f"{'' if summary['complete'] else ' (PARTIAL)'} -> {run_dir}")


def preflight(argv: list[str]) -> None:
    """Compose and convert the settings of the first job (the first value of each sweep) before Hydra starts, so
    that an unknown key or group option or a value out of range fails before any run folder is made. Skipped when
    Hydra options other than ``-m`` are given (``--cfg``, ``--config-name``, ...: Hydra's own business)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    if any(a.startswith("-") and a not in ("-m", "--multirun") for a in argv):
        return
    first = []
    for o in OverridesParser.create().parse_overrides([a for a in argv if not a.startswith("-")]):
        value = next(iter(o.sweep_string_iterator()), None) if o.is_sweep_override() else None
        first.append(o.input_line if value is None else f"{o.get_key_element()}={value}")
    build(EvalCfg, compose("evaluate", first))


def main(argv: list[str]) -> int:
    if argv and argv[0] in ("-h", "--usage"):
        print(USAGE)
        return 0
    try:
        preflight(argv)
    except Exception as e:  # noqa: BLE001 - a bad override or setting: one line, nothing written
        if debug() or not is_input_error(e):
            raise
        return fail(PROG, e)
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from bishtorch.eval.runs import run_evaluation

    @hydra.main(config_path=str(CONFIG_DIR), config_name="evaluate", version_base="1.3")
    def app(dcfg) -> float:
        config = OmegaConf.to_container(dcfg, resolve=True)
        run_dir = Path(HydraConfig.get().runtime.output_dir)
        try:
            cfg = build(EvalCfg, config)
            summary = run_evaluation(cfg, config, run_dir)
        except Exception as e:  # noqa: BLE001 - a bad setting or input of this job: one line, exit code 2
            if debug() or not is_input_error(e):
                raise
            raise SystemExit(fail(PROG, e)) from None
        _print_summary(cfg, run_dir, summary)
        return float(summary["cat_acc"])

    saved = sys.argv
    sys.argv = [PROG, *argv]
    try:
        app()
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = saved
    return 0
