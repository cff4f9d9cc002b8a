"""Prints the fuzz cases per family and error class at the end of a run (see :mod:`tests.fuzz.counting`)."""

import json
import os

from tests.fuzz.counting import COUNTS
from tests.scene.test_recording import good, scan  # noqa: F401  (the recordings' fixtures)


def pytest_terminal_summary(terminalreporter):
    if not COUNTS:
        return
    tr = terminalreporter
    tr.section("fuzz cases per family and error class")
    fams = sorted({f for f, _ in COUNTS})
    for fam in fams:
        row = {c: n for (f, c), n in COUNTS.items() if f == fam}
        tr.write_line(f"{fam:<11} {sum(row.values()):>4}  " + ", ".join(f"{c} {n}" for c, n in sorted(row.items())))
    tr.write_line(f"{'total':<11} {sum(COUNTS.values()):>4}")
    out = os.environ.get("BISHTORCH_FUZZ_COUNTS")
    if out:
        with open(out, "w") as f:
            json.dump({f"{fam}/{cls}": n for (fam, cls), n in sorted(COUNTS.items())}, f, indent=1)
