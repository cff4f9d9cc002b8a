"""Slow, obvious twin of :mod:`bishtorch.ops.hausdorff`: brute force on column sets (spec section 4.1)."""

import numpy as np

from bishtorch.ops.hausdorff import BIG


def columns(row) -> set[int]:
    """Foreground columns of one bool row ``[W]``, border columns ``0`` and ``W-1`` dropped."""
    row = np.asarray(row, dtype=bool)
    return {int(x) for x in np.nonzero(row)[0] if 0 < x < row.shape[0] - 1}


def background_class_naive(cols: set[int]) -> set[int]:
    """``{x : min-1 <= x <= max+1, x not in cols}``; empty for an empty row."""
    if not cols:
        return set()
    return {x for x in range(min(cols) - 1, max(cols) + 2) if x not in cols}


def directed_naive(a: set[int], b: set[int]) -> int:
    """``max_{x in a} min_{y in b} |x - y|`` by brute force."""
    return max(min(abs(x - y) for y in b) for x in a)


def row_distance_naive(a, b) -> int:
    """Bi-class symmetric Hausdorff distance of two bool rows ``[W]``; :data:`BIG` if one is empty."""
    A, B = columns(a), columns(b)
    if not A or not B:
        return BIG
    Ab, Bb = background_class_naive(A), background_class_naive(B)
    return max(directed_naive(A, B), directed_naive(B, A), directed_naive(Ab, Bb), directed_naive(Bb, Ab))
