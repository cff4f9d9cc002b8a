"""``bishtorch bench [NAME ...] [--device cpu|cuda|auto]``: run benchmarks, write JSON, print medians.

Benchmarks live in :mod:`bishtorch.benchmarks` (``bm_<NAME>.py``, kept apart from the tests: pytest does not collect
them); each has ``main(argv)`` (the same as ``python -m bishtorch.benchmarks.bm_<NAME>``) that measures, prints a
summary and writes ``experiments/benchmarks/<name>.json`` with the commit, versions, threads and device.
"""

import argparse
import importlib
import sys

from bishtorch.benchmarks import available
from bishtorch.device import resolve_device


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="bishtorch bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default all: {', '.join(available())})")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto")
    args = parser.parse_args(argv)
    names = args.names or available()
    unknown = sorted(set(names) - set(available()))
    if unknown:
        print(f"bishtorch bench: unknown benchmark(s) {unknown}; available: {available()}", file=sys.stderr)
        return 2
    device = resolve_device(args.device)
    for name in names:
        module = importlib.import_module(f"bishtorch.benchmarks.bm_{name}")
        print(f"== {name} on {device}", flush=True)
        module.main(["--device", str(device)])
    return 0
