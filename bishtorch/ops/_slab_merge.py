"""Greedy agglomeration of slab nodes (spec sections 5.1-5.3), Python path of :mod:`bishtorch.ops.slabs`.

The greedy merge is sequential per image: a heap of ``(min-persistence, index)`` with lazy invalidation replaces
the ``O(H)`` argmin (same pick: first index on ties), alive neighbours are a doubly linked list, all scalars
are Python ints and floats (:func:`_cut_image`, :func:`_agglomerate`; both modes). Persistences:
:func:`persistence` (float32 in fidelity mode, as the released code). The numba kernel
(:mod:`bishtorch.ops._slabs_cpu`) is a line-for-line port of these two functions.
"""

import functools
import gc
import heapq
import math
import struct

import numpy as np

from bishtorch.ops._slab_rows import _Image, _prepare

FLT_MAX = float(np.finfo(np.float32).max)
"""The C++ "+inf" persistence (``FLT_MAX``)."""
_F32 = struct.Struct("f")


def round32(x: float) -> float:
    """``x`` rounded to the nearest float32 (as a Python float)."""
    return _F32.unpack(_F32.pack(x))[0]


@functools.lru_cache(maxsize=16)
def _sqrt_table(H: int, f32: bool) -> list[float]:
    """``sqrt(w)`` for ``w = 0 .. H + 1`` (the persistence weights): doubles, or float32 values (``f32``)."""
    return [round32(math.sqrt(w)) if f32 else math.sqrt(w) for w in range(H + 2)]


def persistence(sq: float, d: int, f32: bool) -> float:
    """Persistence ``sqrt(w) * d`` from ``sq = sqrt(w)`` of :func:`_sqrt_table`.

    ``f32`` (fidelity mode): as the released code computes and stores it, float32 ``sqrtf(w) * d``. The
    product of a float32 and an integer below ``2**24`` is exact in double, so rounding it once to float32 is
    the float32 product. Otherwise a double. (Rounding the double ``sqrt(w) * d`` to float32 instead turns
    mathematically equal weights such as ``sqrt(18) * 22`` and ``sqrt(8) * 33`` into ties and disagrees with
    the released code on 3 of the 538 golden silhouettes; comparing doubles disagrees on 2 of 4,080 PSB
    cuts, Teddy_170 view 18 h and Octopus_132 view 31 v.)
    """
    return round32(sq * d) if f32 else sq * d

def _node_list(n: int) -> tuple[list[bool], list[int], list[int]]:
    """``(merged, prv, nxt)`` of ``n`` alive nodes: no node merged, a doubly linked list ending in ``-1``."""
    return [False] * n, list(range(-1, n - 1)), list(range(1, n)) + [-1] if n else []


def _agglomerate(img: _Image, start: list, end: list, up: list, down: list, height: list, K: int,
                 clean: bool, min_lines: int) -> list[tuple[int, int, int]]:
    """Greedy merge to ``K`` nodes then thin-slab post-merge (spec sections 5.2, 5.3), quirks included.

    The pick (smallest min-persistence, first index on ties) is a heap of ``(minp, index)`` with lazy
    invalidation: an entry is current iff its node is alive and still has that ``minp``, and every
    change of an alive node's ``minp`` pushes a new entry, so the smallest current entry is exactly
    the argmin with ties to the smallest index. Alive neighbours are a doubly linked list.
    """
    nearest, dist = img.nearest, img.dist
    SQ = _sqrt_table(img.H, not clean)  # fidelity: float32 persistences
    rep = list(start)
    minp = [u if u < d else d for u, d in zip(up, down, strict=True)]
    n = len(start)
    merged, prv, nxt = _node_list(n)
    heap = None

    def merge(idx: int) -> None:  # spec section 5.2 items 2-6; -1 stands for "none"
        n = len(start)
        up_, below = prv[idx], nxt[idx]
        if clean:
            if up_ < 0 and below < 0:
                return
            into_up = below < 0 or (up_ >= 0 and up[idx] < down[idx])
        else:
            if up_ < 0:
                up_ = 0  # clamped even if node 0 is merged
            if below < 0:
                below = n - 1  # clamped to the last index (maybe idx itself)
            into_up = up[idx] < down[idx]
        if up_ < 0:
            upprev = -1
        elif merged[up_]:  # only a clamped node 0
            upprev = next((j for j in range(up_ - 1, -1, -1) if not merged[j]), -1)
        else:
            upprev = prv[up_]
        if below < 0:
            belownext = -1
        elif merged[below]:  # only a clamped last node
            belownext = next((j for j in range(below + 1, n) if not merged[j]), -1)
        else:
            belownext = nxt[below]
        if not clean and upprev < 0:
            upprev = 0
        t = up_ if into_up else below
        s = start[t] if start[t] < start[idx] else start[idx]
        e = end[t] if end[t] > end[idx] else end[idx]
        start[t], end[t], height[t] = s, e, e - s + 1
        rt = rep[t] = nearest[(s + e) // 2]
        if into_up:
            nb_up, nb_down = upprev, below
            if clean:
                do_up, do_down = nb_up >= 0, nb_down >= 0
            else:
                do_up, do_down = up_ > 0, below != n - 1
                if not do_down:
                    down[t] = FLT_MAX
        else:
            nb_up, nb_down = up_, belownext
            if clean:
                do_up, do_down = nb_up >= 0, nb_down >= 0
            else:
                do_up = up_ > 0
                if not do_up:
                    up[t] = FLT_MAX
                do_down = below != n - 1 and belownext >= 0
        if clean:
            if nb_up < 0:
                up[t] = FLT_MAX
            if nb_down < 0:
                down[t] = FLT_MAX
        if do_up:
            rb = rep[nb_up]
            w = abs(rt - rb) + 1 if clean else abs(rt - rb + 1)  # the source puts the "+1" inside
            up[t] = down[nb_up] = persistence(SQ[w], dist(rt, rb), not clean)
        if do_down:
            rb = rep[nb_down]
            w = abs(rt - rb) + 1 if clean else abs(rt - rb + 1)
            down[t] = up[nb_down] = persistence(SQ[w], dist(rt, rb), not clean)
        for j in (t, nb_up if do_up else t, nb_down if do_down else t):
            mj = minp[j] = up[j] if up[j] < down[j] else down[j]
            if heap is not None and not merged[j]:  # a clamped target may be merged: unpickable
                heappush(heap, (mj, j))
        merged[idx] = True  # unlink idx from the alive list
        p, q = prv[idx], nxt[idx]
        if p >= 0:
            nxt[p] = q
        if q >= 0:
            prv[q] = p

    heappush, heappop = heapq.heappush, heapq.heappop
    heap = [(m, i) for i, m in enumerate(minp)]
    heapq.heapify(heap)
    for _ in range(max(0, n - K)):  # each step removes one alive node
        while heap:
            p, i = heappop(heap)
            if minp[i] == p and not merged[i]:
                break
        else:
            break
        if not p < FLT_MAX:  # every alive node at +inf: the C++ loops forever here
            break
        merge(i)
        if not merged[i]:  # clean mode, only alive node: not merged, stays pickable
            heappush(heap, (p, i))
    heap = None
    alive = [i for i in range(n) if not merged[i]]  # new node list, merged flags cleared
    start, end, rep, height = ([a[i] for i in alive] for a in (start, end, rep, height))
    up, down = [up[i] for i in alive], [down[i] for i in alive]
    minp = [u if u < d else d for u, d in zip(up, down, strict=True)]
    n = len(alive)
    merged, prv, nxt = _node_list(n)
    for i in sorted(range(n), key=minp.__getitem__):  # stable
        if not merged[i] and height[i] <= min_lines:
            merge(i)
    return [(start[i], end[i], rep[i]) for i in range(n) if not merged[i]]


def _cut_image(img: _Image, consec: list, K: int, clean: bool, min_lines: int) -> list[tuple[int, int, int]]:
    """Initial nodes (spec section 5.1) of one analysed image, then :func:`_agglomerate`.

    Args:
        consec: ``[H]`` ``consec[r] = d(row r, row r-1)`` where both rows are non-empty and both
            single-run, ``-1`` where both are non-empty otherwise (computed here), else ignored.
    """
    ne, H, dist = img.ne, img.H, img.dist
    keys = [r for r in range(1, H) if ne[r] and ne[r - 1]]
    for r in keys:
        if consec[r] < 0:
            consec[r] = dist(r - 1, r)
    if clean:  # every component's first row gets a node too
        has = [False] + [ne[r] and ne[r - 1] for r in range(1, H)]
        lone = [r for r in range(H) if ne[r] and not (r > 0 and ne[r - 1]) and not (r + 1 < H and has[r + 1])]
        keys = sorted(set(keys) | set(lone))
        # a component's first row joins the node of its second row
        start = [r - 1 if has[r] and (r == 1 or not ne[r - 2]) else r for r in keys]
    else:  # only the very first node covers the row above its key
        start = [r - 1 if i == 0 else r for i, r in enumerate(keys)]
    end = list(keys)

    def dist_at(k: int) -> float:  # C++ map operator[]: absent keys read 0
        if 0 < k < H and ne[k] and ne[k - 1]:
            return float(consec[k])
        if not clean or not (0 < k < H):
            return 0.0
        a = next((r for r in range(k - 1, -1, -1) if ne[r]), None)
        b = next((r for r in range(k, H) if ne[r]), None)
        return FLT_MAX if a is None or b is None else float(dist(a, b))

    n = len(keys)
    up = [FLT_MAX if i == 0 else dist_at(start[i]) for i in range(n)]
    down = [FLT_MAX if (i == n - 1 and (n > 1 or clean)) else dist_at(end[i] + 1) for i in range(n)]
    height = [e - s + 1 for s, e in zip(start, end, strict=True)] if clean else [1] * n  # code: 1
    return _agglomerate(img, start, end, up, down, height, K, clean, min_lines)


def _cut_batch(fg: np.ndarray, K: int, mode: str, min_lines: int) -> list[list[tuple[int, int, int]]]:
    """Slabs of every image of ``fg [N, H, W]`` (bool, border columns cleared).

    The cut allocates many short-lived small containers (heap entries, run lists) and no reference
    cycles; the cyclic garbage collector is paused meanwhile (it would otherwise rescan every
    long-lived object of the process many times, ~25% of the time).
    """
    was = gc.isenabled()
    gc.disable()
    try:
        clean = mode == "clean"
        return [_cut_image(img, consec, K, clean, min_lines) for img, consec, _, _ in _prepare(fg)]
    finally:
        if was:
            gc.enable()
