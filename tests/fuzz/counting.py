"""The fuzz suite's bookkeeping: :func:`expect` asserts that a bad input ends as the named error class and counts
the case under its family and class; the counts are printed at the end of a run (``tests/fuzz/conftest.py``) and
written to ``$BISHTORCH_FUZZ_COUNTS`` (JSON) when that is set, so that the note can state them:

    BISHTORCH_FUZZ_COUNTS=/tmp/fuzz.json python -m pytest -q tests/fuzz
"""

from collections import Counter
from contextlib import contextmanager
from pathlib import Path

import pytest

COUNTS: Counter = Counter()       # (family, error class) -> cases
FAMILIES = ("clouds", "ops", "pipeline", "files", "banks", "recordings", "settings", "cli")


@contextmanager
def expect(family: str, cls: type[BaseException], match: str | None = None):
    """``pytest.raises(cls, match=match)``, counted as one case of ``family``."""
    assert family in FAMILIES, family
    with pytest.raises(cls, match=match) as info:
        yield info
    COUNTS[(family, cls.__name__)] += 1


def count(family: str, what: str) -> None:
    """Count a bad input whose documented outcome is a result, not an error (``what``: e.g. "recomputed")."""
    assert family in FAMILIES, family
    COUNTS[(family, what)] += 1


def files_under(folder: Path) -> set[str]:
    """Every file and folder under ``folder`` (relative paths): to assert that a failure wrote nothing."""
    folder = Path(folder)
    return {str(p.relative_to(folder)) for p in folder.rglob("*")} if folder.exists() else set()
