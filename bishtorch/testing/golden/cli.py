"""``bishtorch golden-check DIR [--mode fidelity|clean] [--sets a,b,...]``.

For every subfolder of ``DIR`` named after a known golden set, imports ``bishtorch.testing.golden.<set>`` and
calls its ``check_set(set_dir, mode)``. Prints one line per set, then ``golden: A/N cases agree``
(over the sets whose ``counts_for_exit`` is True). Exit status 1 when a counted set disagrees in
fidelity mode, when a set has no checker yet ("not implemented") or when a checker fails.
"""

import argparse
import importlib
import sys
import traceback
from pathlib import Path

from bishtorch import paths

KNOWN_SETS = ("rows", "slabs", "distances", "transfer", "pipeline", "excluded")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bishtorch golden-check", description=__doc__.splitlines()[0])
    p.add_argument("dir", nargs="?", default=None, type=Path,
                   help=f"folder holding the set folders (default: {paths.golden_dir()})")
    p.add_argument("--mode", choices=("fidelity", "clean"), default="fidelity")
    p.add_argument("--sets", default=None, help="comma-separated subset of " + ",".join(KNOWN_SETS))
    p.add_argument("-v", "--verbose", action="store_true", help="print every disagreement")
    return p


def _load(name: str):
    """The checker module of set ``name``, or None when it does not exist yet."""
    mod = f"bishtorch.testing.golden.{name}"
    try:
        return importlib.import_module(mod)
    except ModuleNotFoundError as e:
        if e.name == mod:
            return None
        raise


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    root = args.dir or paths.golden_dir()
    wanted = KNOWN_SETS if args.sets is None else tuple(s.strip() for s in args.sets.split(",") if s)
    unknown = [s for s in wanted if s not in KNOWN_SETS]
    if unknown:
        print(f"golden-check: unknown set(s) {', '.join(unknown)}", file=sys.stderr)
        return 2
    if not root.is_dir():
        print(f"golden-check: no folder {root}", file=sys.stderr)
        return 2
    total = agree = 0
    failed = False
    found = [s for s in KNOWN_SETS if s in wanted and (root / s).is_dir()]
    if not found:
        print(f"golden-check: no known set folder in {root}", file=sys.stderr)
        return 2
    for name in found:
        try:
            module = _load(name)
            if module is None:
                print(f"{name}: not implemented")
                failed = True
                continue
            res = module.check_set(root / name, args.mode)
        except Exception as e:  # a broken checker must not stop the others
            print(f"{name}: error: {type(e).__name__}: {e}")
            if args.verbose:
                traceback.print_exc()
            failed = True
            continue
        line = f"{name}: {res.n_agree}/{res.n_cases} cases agree"
        if not res.counts_for_exit:
            line += " (not counted)"
        if res.worst:
            line += f"; worst: {res.worst}"
        print(line)
        if args.verbose:
            for d in res.details:
                print(f"  {d}")
        if res.counts_for_exit:
            total += res.n_cases
            agree += res.n_agree
            if args.mode == "fidelity" and res.n_agree != res.n_cases:
                failed = True
    if total == 0 and not failed:
        print(f"golden-check: no golden case found in the set folders of {root}", file=sys.stderr)
        return 2
    print(f"golden: {agree}/{total} cases agree")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
