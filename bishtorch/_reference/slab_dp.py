"""Slow, obvious twins of :mod:`bishtorch.ops.slab_dp`: brute-force enumeration of monotone surjective
maps, and the released code's table written out with Python lists."""

import itertools

from bishtorch.ops.slab_dp import INF_COST


def monotone_maps(m: int, n: int):
    """All maps ``f: {0..m-1} -> {0..n-1}``, ``f(0) = 0``, ``f(m-1) = n-1``, steps in ``{0, 1}``."""
    for ups in itertools.combinations(range(1, m), n - 1):  # positions where f steps up
        f, cur = [], 0
        for i in range(m):
            cur += i in ups
            f.append(cur)
        yield f


def slab_dp_naive(C, m: int, n: int, mode: str = "fidelity") -> int:
    """DP cost by brute force (``m >= n``) or by the spec's closed form of the ``m < n`` quirk.

    Args:
        C: nested lists / array ``[Kt][Kd]`` of costs.
        m, n: valid slab counts.
    """
    if m == 0 or n == 0:
        if mode == "fidelity":
            return 0 if m == 0 else INF_COST
        return 0 if m == n else INF_COST
    if m < n:
        if mode == "clean":
            return INF_COST
        return sum(int(C[k][k + n - m]) for k in range(1, m))
    return min(sum(int(C[i][f[i]]) for i in range(m)) for f in monotone_maps(m, n))


def slab_dp_table_naive(C, m: int, n: int) -> list[list[int]]:
    """The released code's table ``T [m][n]``, literally (spec section 6.2 / 6.3)."""
    T = [[0] * n for _ in range(m)]
    T[0][0] = int(C[0][0])
    for i in range(1, m):
        T[i][0] = T[i - 1][0] + int(C[i][0])
        for j in range(1, n):
            if j < i:
                T[i][j] = int(C[i][j]) + min(T[i - 1][j], T[i - 1][j - 1])
            else:
                T[i][j] = T[i - 1][j - 1] + int(C[i][j])
    return T


def slab_dp_backtrack_naive(C, m: int, n: int) -> list[tuple[int, int]]:
    """Pair list in the released code's order, from :func:`slab_dp_table_naive`."""
    if m == 0 or n == 0:
        return []
    T = slab_dp_table_naive(C, m, n)
    i, j = m - 1, n - 1
    pairs = [(i, j)]
    while i > 0:
        if j == 0:
            i -= 1
        elif j >= i:
            i, j = i - 1, j - 1
        elif T[i - 1][j] <= T[i - 1][j - 1]:  # tie: keep the same bank slab
            i -= 1
        else:
            i, j = i - 1, j - 1
        if (i, j) != (0, 0):
            pairs.append((i, j))
    return pairs + [(0, 0)]
