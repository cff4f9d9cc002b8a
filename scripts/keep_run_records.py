"""Copy the records of run folders (no checkpoints, no per-point predictions) into the repository.

    python scripts/keep_run_records.py /work/runs/psb15-pointnet-cpu [...] [--into experiments/runs]

Run folders live under ``outputs/`` (git-ignored) or outside the checkout; their checkpoints and per-point
predictions are large and derived from research-only data, so they are never committed. What a report and a
reader need is small: ``run.json``, ``summary.json``, ``results.json``, ``folds/*.json`` (per test cloud: true
and predicted category, labelled points and points right), a PointNet run's per-fold ``metrics.json``, its
training logs (``log.csv``) and curves (``curves.png``). This copies exactly those, so that ``bishtorch report
experiments/runs/...`` can rebuild the tables from the repository, and a partial run's finished folds land as
they finish. Files are copied atomically; copying again refreshes them.
"""

import argparse
import sys
from pathlib import Path

from bishtorch.paths import REPO_ROOT as REPO
from bishtorch.provenance import write_bytes

#: what is kept, as globs relative to a run folder
RECORDS = (
    "run.json",
    "summary.json",
    "results.json",
    "curves.png",
    "folds/*.json",
    "rep*/fold*/metrics.json",
    "rep*/fold*/*/log.csv",
    "rep*/fold*/*/curves.png",
    "pretrain/*/log.csv",
    "pretrain/*/curves.png",
)


def keep(run: Path, into: Path) -> list[Path]:
    """Copy the records of ``run`` into ``into / run.name``; returns the files written."""
    if not (run / "run.json").is_file():
        raise FileNotFoundError(f"{run}: not a run folder (no run.json)")
    out = []
    for pattern in RECORDS:
        for src in sorted(run.glob(pattern)):
            dst = into / run.name / src.relative_to(run)
            write_bytes(dst, src.read_bytes())
            out.append(dst)
    if list(run.glob("rep*/fold*/*/log.csv")):  # a PointNet run, maybe unfinished: its curves as they stand
        from baselines.pointnet.curves import plot_run_curves

        png = plot_run_curves(run, title=f"{run.name}: training loss and validation accuracy per epoch")
        out.append(write_bytes(into / run.name / "curves.png", png))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--into", type=Path, default=REPO / "experiments" / "runs")
    a = p.parse_args(argv)
    try:
        for run in a.runs:
            files = keep(run, a.into)
            print(f"{run} -> {a.into / run.name}: {len(files)} files")
    except FileNotFoundError as e:
        print(f"keep_run_records: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
