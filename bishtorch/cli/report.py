"""``bishtorch report RUN_DIR_OR_GLOB... [--out experiments/report] [--title ...]``: the comparison report.

Collects experiment run folders (a folder holding run folders is searched recursively for ``run.json``),
summarizes them and writes ``report.md``, ``report.html``, ``results.json`` and ``figures/`` beside the paper's
Tables II and III (``experiments/paper_results.json``). Prints one line per written file. ``--carry
experiments/report/results.json`` keeps the rows of an earlier report whose run folders are gone (marked carried).
"""

import argparse
import sys

from bishtorch.eval.report import DEFAULT_OUT, DEFAULT_PAPER, DEFAULT_TITLE, write_report
from bishtorch.eval.summary import RunFormatError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bishtorch report", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="*", metavar="RUN_DIR_OR_GLOB",
                        help="run folders, globs, or folders searched recursively for run.json")
    parser.add_argument("--carry", metavar="RESULTS_JSON",
                        help="an earlier report's results.json: its rows that no given run replaces are kept, "
                             "marked carried (for rows whose run folders are gone)")
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="output folder (default experiments/report)")
    parser.add_argument("--title", default=DEFAULT_TITLE, help="report title")
    parser.add_argument("--paper", default=str(DEFAULT_PAPER), help="the paper's numbers (JSON)")
    parser.add_argument("--trials", help="grasping-trials summary.json (bishtorch trials): Fig. 11, 12, Table IV")
    parser.add_argument("--selection", help="selection-protocol folder (scripts/selection.py): ablation, yaw curves")
    parser.add_argument("--fidelity-gap", metavar="RESULTS_JSON",
                        help="the fidelity-gap aggregates (scripts/fidelity_gap.py summary --json): hypotheses table")
    parser.add_argument("--examples-per-category", type=int, default=2,
                        help="segmented example pictures per category and row (0: none)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if not args.runs and not args.carry:
        parser.error("give run folders, --carry RESULTS_JSON, or both")
    try:
        write_report(args.runs, args.out, paper_path=args.paper, title=args.title,
                     examples_per_category=args.examples_per_category, trials=args.trials, carry=args.carry,
                     selection=args.selection, fidelity_gap=args.fidelity_gap)
    except (FileNotFoundError, RunFormatError) as e:
        print(f"bishtorch report: {e}", file=sys.stderr)
        return 2
    except ValueError as e:  # read_json on a file that is not valid JSON: the message names the file
        if "not valid JSON" not in str(e):
            raise
        print(f"bishtorch report: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
