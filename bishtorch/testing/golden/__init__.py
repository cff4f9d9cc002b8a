"""Checks of our kernels against the golden vectors of the released C++ (``bishtorch golden-check``).

One module per golden set (``rows``, ``slabs``, ``distances``, ...), each with
``check_set(set_dir: Path, mode: str) -> GoldenSetResult``; :mod:`bishtorch.testing.golden.cli` runs them.
"""
