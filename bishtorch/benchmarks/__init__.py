"""Benchmarks (``bm_<name>.py``, run with ``bishtorch bench NAME``): median and IQR over repeats, JSON with metadata
under ``experiments/benchmarks/`` (:mod:`bishtorch.benchmarks.common`). Their inputs come from the tested factories
(:mod:`bishtorch.testing.scenes`); ``bm_bish`` and ``bm_render`` still take theirs from the repository's ``tests``
(run them from a checkout)."""

from pathlib import Path

__all__ = ["available"]


def available() -> list[str]:
    """The benchmark names (``bm_<name>.py`` of this package)."""
    return sorted(p.stem[3:] for p in Path(__file__).parent.glob("bm_*.py"))
