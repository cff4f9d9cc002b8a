"""Slab cutting of binary silhouettes (bish_spec.md section 5), batched where it can be.

Implementation (CPU, numpy + plain Python; input on another device is copied to the CPU):

* one numpy pass over the whole batch finds every row's foreground runs, the nearest non-empty row
  of every row (representative rows) and the consecutive-row distances of single-run row pairs;
* row distances are run based and exact (same values as :mod:`bishtorch.ops.hausdorff`): two
  single-run rows are ``max(|a1 - b1|, |a2 - b2|)`` apart; rows with equal run counts often resolve
  by run-to-run matching (:func:`_aligned`); the rest read small ``bytes`` distance transforms built
  once per multi-run row (:func:`_row_detail`); results are cached per image;
* the greedy merge is sequential per image: a heap of ``(min-persistence, index)`` with lazy
  invalidation replaces the ``O(H)`` argmin (same pick: first index on ties), alive neighbours are a
  doubly linked list, all scalars are Python ints and floats. Fidelity mode runs a specialised loop
  (:func:`_cut_fidelity`); clean mode the generic one (:func:`_cut_image`, :func:`_agglomerate`),
  which also serves as a cross-check of the fidelity loop in the tests.

Modes:

* ``"fidelity"`` reproduces the released C++ (``HausdorffImageSimplify::run``) exactly, quirks included:
  an absent distance-map key reads 0 (the last row of a component merges across an empty gap
  first), a component's first row after an empty row is in no node, missing neighbours are clamped
  to node 0 / the last node even when those are merged, the "+1" sits inside the absolute value of
  the persistence weight, some neighbour updates are skipped at the list ends, a last node that
  merges downwards merges into itself (its rows leave every slab), thin-slab post-merge of nodes
  with ``<= 8`` rows, zero-slab outputs. The C++ would loop forever when every alive node has
  infinite persistence; here the greedy loop stops instead (never hit by the golden inputs).
  Persistences are computed and compared in double precision. Mathematically equal weights such as
  ``sqrt(18) * 22`` and ``sqrt(8) * 33`` are then ordered by their double rounding; rounding them to
  float32 first (``FLT_MAX`` suggests float fields) turns such pairs into exact ties and disagrees
  with the released code on 3 of the 538 golden silhouettes (slabs, transfer, pipeline sets), while
  double (or float32 sqrt and product) arithmetic agrees on all of them.
* ``"clean"`` changes exactly these: distances across an empty gap are computed between the two
  nearest non-empty rows instead of reading 0; every component's first row belongs to a node;
  missing neighbours are absent, not clamped (a node merges towards the side that exists, and the
  only alive node is never merged); the persistence weight is ``sqrt(|Δ| + 1)``; neighbour
  persistences are always updated after a merge; a non-empty silhouette keeps at least one slab
  (a 1-row shape gets one 1-row slab). Clean-mode slabs are disjoint, ordered and cover every
  non-empty row between the first and the last.
"""

import functools
import gc
import heapq
import math

import numpy as np
import torch
from torch import Tensor

from bishtorch.structures import Slabs

FLT_MAX = float(np.finfo(np.float32).max)
"""The C++ "+inf" persistence (``FLT_MAX``)."""
MIN_LINES = 8
"""Post-merge threshold: slabs with at most this many rows are merged away."""
MODES = ("fidelity", "clean")


def _dt_list(S: list[int], E: list[int], W: int) -> list[int]:
    """Distance transform ``[W]`` of the runs ``[S[k], E[k]]`` of one row, as a Python list."""
    out = list(range(S[0], 0, -1))
    n = len(S)
    for k in range(n):
        out += [0] * (E[k] - S[k] + 1)
        if k + 1 < n:
            L = S[k + 1] - E[k] - 1  # gap length
            out += range(1, (L + 1) // 2 + 1)
            out += range(L // 2, 0, -1)
    out += range(1, W - E[-1])
    return out


_UP, _DOWN, _ZERO = bytes(range(256)), bytes(range(255, -1, -1)), bytes(256)
_TENT = [bytes(min(k, L + 1 - k) for k in range(1, L + 1)) for L in range(257)]
"""``_TENT[L]``: distance transform inside a segment of ``L`` pixels bounded by the other class."""


def _row_detail(S: list[int], E: list[int], W: int) -> tuple:
    """Distance transforms, run endpoints and gap midpoints of both classes of one non-empty row.

    A directed distance ``h(A, B)`` is the maximum of ``DT_B`` over the run endpoints of ``A`` and the
    gap midpoints of ``B`` that lie in ``A`` (``DT_B`` is piecewise linear on a run of ``A``, with
    interior maxima only at ``B``'s gap midpoints). Midpoints come with their ``DT`` value.

    Returns:
        ``(dt_fg, points_fg, mids_fg, dt_bg, points_bg, mids_bg)``; the distance transforms are
        ``bytes`` for ``W <= 256`` (pasted from constant ramps), lists otherwise.
    """
    f, l = S[0], E[-1]
    if W > 256:
        BS = [f - 1] + [e + 1 for e in E]
        BE = [s - 1 for s in S] + [l + 1]
        mids_f = [((E[k] + S[k + 1]) // 2, (S[k + 1] - E[k]) // 2) for k in range(len(S) - 1)]
        mids_b = [((s + e) // 2, (e - s + 2) // 2) for s, e in zip(S, E, strict=True)]
        return _dt_list(S, E, W), S + E, mids_f, _dt_list(BS, BE, W), BS + BE, mids_b
    pf = [_DOWN[255 - f:255]]  # x < f: f - x
    pb = [_DOWN[256 - f:255], b"\0"]  # x < f - 1: f - 1 - x; then the pixel f - 1
    pts_b = [f - 1, l + 1]
    mids_f, mids_b = [], []
    pe = -1
    for s, e in zip(S, E, strict=True):
        if pe >= 0:  # a hole of L pixels between runs
            L = s - pe - 1
            pf.append(_TENT[L])
            pb.append(_ZERO[:L])
            mids_f.append(((pe + s) // 2, (s - pe) // 2))
            pts_b.append(pe + 1)
            pts_b.append(s - 1)
        pf.append(_ZERO[:e - s + 1])
        pb.append(_TENT[e - s + 1])
        mids_b.append(((s + e) // 2, (e - s + 2) // 2))
        pe = e
    pf.append(_UP[1:W - l])  # x > l: x - l
    pb.append(b"\0")  # the pixel l + 1, then x - l - 1
    pb.append(_UP[1:W - 1 - l])
    return b"".join(pf), S + E, mids_f, b"".join(pb), pts_b, mids_b


def _multi_multi(da: tuple, db: tuple) -> int:
    """Distance of two rows from their :func:`_row_detail` (the four directed distances)."""
    fa, pfa, mfa, ba, pba, mba = da
    fb, pfb, mfb, bb, pbb, mbb = db
    h = max(max(map(fb.__getitem__, pfa)), max(map(fa.__getitem__, pfb)),
            max(map(bb.__getitem__, pba)), max(map(ba.__getitem__, pbb)))
    for m, g in mfb:  # a gap midpoint of one row that lies in the other row
        if g > h and fa[m] == 0:
            h = g
    for m, g in mfa:
        if g > h and fb[m] == 0:
            h = g
    for m, g in mbb:
        if g > h and ba[m] == 0:
            h = g
    for m, g in mba:
        if g > h and bb[m] == 0:
            h = g
    return h


def _single_multi(a1: int, a2: int, fb: int, lb: int, db: tuple) -> int:
    """Distance between the single-run row ``[a1, a2]`` and a row with :func:`_row_detail` ``db``
    spanning ``[fb, lb]``: the general rule with the single-run side in closed form."""
    dtf, _, mids_f, dtb, pts_b, _ = db
    h = dtf[a1]  # h(A, B) on the foreground: A's endpoints and B's gap midpoints inside A
    v = dtf[a2]
    if v > h:
        h = v
    for m, g in mids_f:
        if g > h and a1 <= m <= a2:
            h = g
    v = a1 - fb  # h(B, A): the extreme points of B
    if v > h:
        h = v
    v = lb - a2
    if v > h:
        h = v
    p, q = a1 - 1, a2 + 1  # the background class of A is {p, q}
    v = dtb[p]
    if v > h:
        h = v
    v = dtb[q]
    if v > h:
        h = v
    for x in pts_b:  # h(B_bg, A_bg): B_bg's run endpoints ...
        u = x - p if x > p else p - x
        w = x - q if x > q else q - x
        if w < u:
            u = w
        if u > h:
            h = u
    g = (a2 - a1 + 2) // 2  # ... and the midpoint between p and q when it is in B_bg
    if g > h and dtb[(a1 + a2) // 2] == 0:
        h = g
    return h


def _aligned(Sa: list[int], Ea: list[int], Sb: list[int], Eb: list[int]) -> int:
    """Distance of two rows with the same number of runs when run-to-run matching is tight, else -1.

    Matching run ``k`` to run ``k`` (and hole to hole) bounds the distance by
    ``D = max_k max(|Sa_k - Sb_k|, |Ea_k - Eb_k|)``. It equals ``D`` when an endpoint that attains
    ``D`` is also ``D`` away from the other row's neighbouring run (then that endpoint is ``D`` away
    from the whole other row).
    """
    n = len(Sa)
    D = 0
    for k in range(n):
        x = Sa[k] - Sb[k]
        if x < 0:
            x = -x
        if x > D:
            D = x
        x = Ea[k] - Eb[k]
        if x < 0:
            x = -x
        if x > D:
            D = x
    if D == 0:
        return 0
    last = n - 1
    for k in range(n):
        x = Sb[k] - Sa[k]
        if x == D and (k == 0 or Sa[k] - Eb[k - 1] >= D):
            return D
        if x == -D and (k == 0 or Sb[k] - Ea[k - 1] >= D):
            return D
        x = Ea[k] - Eb[k]
        if x == D and (k == last or Sb[k + 1] - Ea[k] >= D):
            return D
        if x == -D and (k == last or Sa[k + 1] - Eb[k] >= D):
            return D
    return -1


class _Image:
    """Rows of one analysed image as run lists, with a cache of row distances (plain Python).

    Two single-run rows ``[a1, a2]`` and ``[b1, b2]`` are at distance ``max(|a1 - b1|, |a2 - b2|)``
    (the background class part never exceeds that); rows with the same run count often resolve by
    :func:`_aligned`; other pairs use :func:`_row_detail` (built once per multi-run row).
    """

    __slots__ = ("H", "W", "S", "E", "ne", "nearest", "F", "L", "MU", "cache", "detail")

    def __init__(self, H: int, W: int, S: list, E: list, ne: list, nearest: list, F: list | None = None,
                 L: list | None = None, MU: list | None = None):
        self.H, self.W, self.S, self.E, self.ne, self.nearest = H, W, S, E, ne, nearest
        self.F = F if F is not None else [s[0] if s else 0 for s in S]  # first and last foreground
        self.L = L if L is not None else [e[-1] if e else 0 for e in E]  # column of each row
        self.MU = MU if MU is not None else [len(s) > 1 for s in S]  # more than one run
        self.cache: dict[int, int] = {}
        self.detail: dict[int, tuple] = {}

    def _detail(self, r: int) -> tuple:
        d = self.detail.get(r)
        if d is None:
            d = self.detail[r] = _row_detail(self.S[r], self.E[r], self.W)
        return d

    def dist(self, a: int, b: int) -> int:
        """Bi-class distance between rows ``a`` and ``b`` (both non-empty)."""
        Sa, Sb = self.S[a], self.S[b]
        na, nb = len(Sa), len(Sb)
        if na == 1 and nb == 1:
            d, e = Sa[0] - Sb[0], self.E[a][0] - self.E[b][0]
            d = d if d >= 0 else -d
            e = e if e >= 0 else -e
            return d if d > e else e
        key = a * self.H + b if a < b else b * self.H + a
        d = self.cache.get(key)
        if d is None:
            Ea, Eb = self.E[a], self.E[b]
            if na == 1:
                d = _single_multi(Sa[0], Ea[0], Sb[0], Eb[-1], self._detail(b))
            elif nb == 1:
                d = _single_multi(Sb[0], Eb[0], Sa[0], Ea[-1], self._detail(a))
            else:
                d = _aligned(Sa, Ea, Sb, Eb) if na == nb else -1
                if d < 0:
                    d = _multi_multi(self._detail(a), self._detail(b))
            self.cache[key] = d
        return d


def _agglomerate(img: _Image, start: list, end: list, up: list, down: list, height: list, K: int,
                 clean: bool, min_lines: int) -> list[tuple[int, int, int]]:
    """Greedy merge to ``K`` nodes then thin-slab post-merge (spec sections 5.2, 5.3), quirks included.

    The pick (smallest min-persistence, first index on ties) is a heap of ``(minp, index)`` with lazy
    invalidation: an entry is current iff its node is alive and still has that ``minp``, and every
    change of an alive node's ``minp`` pushes a new entry, so the smallest current entry is exactly
    the argmin with ties to the smallest index. Alive neighbours are a doubly linked list.
    """
    nearest, dist, sqrt = img.nearest, img.dist, math.sqrt
    rep = list(start)
    minp = [u if u < d else d for u, d in zip(up, down, strict=True)]
    n = len(start)
    merged = [False] * n
    prv = list(range(-1, n - 1))
    nxt = list(range(1, n + 1))
    if n:
        nxt[-1] = -1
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
            up[t] = down[nb_up] = sqrt(w) * dist(rt, rb)  # double, not float32 (module docstring)
        if do_down:
            rb = rep[nb_down]
            w = abs(rt - rb) + 1 if clean else abs(rt - rb + 1)
            down[t] = up[nb_down] = sqrt(w) * dist(rt, rb)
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
    merged = [False] * n
    prv = list(range(-1, n - 1))
    nxt = list(range(1, n + 1))
    if n:
        nxt[-1] = -1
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


def _cut_fidelity(img: _Image, keys: list[int], kval: list[int], K: int, min_lines: int) -> list[tuple[int, int, int]]:
    """Fidelity-mode slabs of one analysed image: :func:`_cut_image` and :func:`_agglomerate`
    specialised to the released code's rules, with the merge step inlined.

    Args:
        keys: distance-map keys (rows ``r >= 1`` with rows ``r`` and ``r - 1`` non-empty), increasing.
        kval: ``d(row r, row r-1)`` for each key, ``-1`` where it is not single-run (computed here).
    """
    nearest, dist = img.nearest, img.dist
    SQ = _sqrt_table(img.H)
    n = len(keys)
    if not n:
        return []
    up = [float(v if v >= 0 else dist(r - 1, r)) for r, v in zip(keys, kval, strict=True)]
    # C++ map operator[]: the key below a node that is absent (empty row, or a row after one) reads 0
    down = [up[i + 1] if keys[i + 1] == keys[i] + 1 else 0.0 for i in range(n - 1)]
    down.append(FLT_MAX if n > 1 else 0.0)  # a single node reads its down from the map
    up[0] = FLT_MAX
    start = list(keys)
    start[0] -= 1  # only the very first node covers the row above its key
    end = list(keys)
    rep = list(start)
    height = [1] * n  # the code stores 1
    minp = [u if u < d else d for u, d in zip(up, down, strict=True)]
    merged = [False] * n
    prv = list(range(-1, n - 1))
    nxt = list(range(1, n + 1))
    nxt[-1] = -1
    heappush, heappop = heapq.heappush, heapq.heappop
    heap = [(m, i) for i, m in enumerate(minp)]
    heapq.heapify(heap)
    greedy = True
    steps = n - K  # greedy merges; each removes one alive node
    order: list[int] = []
    pos = 0
    while True:
        if greedy:  # pick: the alive node of smallest min-persistence, first index on ties
            idx = -1
            if steps > 0:
                steps -= 1
                while heap:
                    p, i = heappop(heap)
                    if minp[i] == p and not merged[i]:  # a current entry (see _agglomerate)
                        if p < FLT_MAX:  # else every alive node is at +inf: the C++ loops forever
                            idx = i
                        break
            if idx < 0:  # thin-slab post-merge on the survivors, merged flags cleared
                greedy = False
                alive = [i for i in range(n) if not merged[i]]
                start, end, rep, height = ([x[i] for i in alive] for x in (start, end, rep, height))
                up, down = [up[i] for i in alive], [down[i] for i in alive]
                minp = [u if u < d else d for u, d in zip(up, down, strict=True)]
                n = len(alive)
                merged = [False] * n
                prv = list(range(-1, n - 1))
                nxt = list(range(1, n + 1))
                if n:
                    nxt[-1] = -1
                order = sorted(range(n), key=minp.__getitem__)  # stable
                continue
        else:
            if pos == len(order):
                break
            idx = order[pos]
            pos += 1
            if merged[idx] or height[idx] > min_lines:
                continue
        # merge idx (spec section 5.2 items 2-6, quirks included)
        last = n - 1
        up_, below = prv[idx], nxt[idx]
        if up_ < 0:
            up_ = 0  # clamped even if node 0 is merged
        if below < 0:
            below = last  # clamped to the last index (maybe idx itself)
        nu = nd = -1  # the neighbours whose persistence with the merged node is recomputed
        if up[idx] < down[idx]:  # into up
            t = up_
            if up_ > 0:  # then up_ is alive; upprev is its alive predecessor, clamped to 0
                nu = prv[up_]
                if nu < 0:
                    nu = 0
            if below != last:
                nd = below
            else:
                down[t] = FLT_MAX
        else:  # into below
            t = below
            if up_ > 0:
                nu = up_
            else:
                up[t] = FLT_MAX
            if below != last:  # then below is alive; belownext is its alive successor, if any
                nd = nxt[below]
        s = start[t] if start[t] < start[idx] else start[idx]
        e = end[t] if end[t] > end[idx] else end[idx]
        start[t], end[t], height[t] = s, e, e - s + 1
        rt = rep[t] = nearest[(s + e) // 2]
        if nu >= 0:  # persistence sqrt(|rt - rb + 1|) * d(rt, rb), in double
            rb = rep[nu]
            d = dist(rt, rb)
            w = rt - rb + 1
            up[t] = down[nu] = SQ[w if w >= 0 else -w] * d
            m = up[nu] if up[nu] < down[nu] else down[nu]
            if m != minp[nu]:  # an unchanged minp keeps its heap entry current
                minp[nu] = m
                if greedy and not merged[nu]:
                    heappush(heap, (m, nu))
        if nd >= 0:
            rb = rep[nd]
            d = dist(rt, rb)
            w = rt - rb + 1
            down[t] = up[nd] = SQ[w if w >= 0 else -w] * d
            m = up[nd] if up[nd] < down[nd] else down[nd]
            if m != minp[nd]:
                minp[nd] = m
                if greedy and not merged[nd]:
                    heappush(heap, (m, nd))
        m = up[t] if up[t] < down[t] else down[t]
        if m != minp[t]:
            minp[t] = m
            if greedy and not merged[t]:  # a clamped target may be merged: it stays unpickable
                heappush(heap, (m, t))
        merged[idx] = True  # unlink idx from the alive list
        p, q = prv[idx], nxt[idx]
        if p >= 0:
            nxt[p] = q
        if q >= 0:
            prv[q] = p
    return [(start[i], end[i], rep[i]) for i in range(n) if not merged[i]]


@functools.lru_cache(maxsize=8)
def _sqrt_table(H: int) -> list[float]:
    """``math.sqrt(w)`` for ``w = 0 .. H + 1`` (the persistence weights; same doubles)."""
    return [math.sqrt(w) for w in range(H + 2)]


def _prepare(fg: np.ndarray) -> list[tuple[_Image, list]]:
    """Run lists, nearest non-empty rows and single-run consecutive distances of ``fg [N, H, W]``
    (bool, border columns already cleared), in one numpy pass over the batch."""
    N, H, W = fg.shape
    if W < 2:
        fg = np.zeros((N, H, 2), dtype=bool)
        W = 2
    # transitions between columns j and j+1, flat over [N, H, W-1]; with the border columns cleared
    # they alternate run start (col j+1), run end (col j) within each row
    tr = np.flatnonzero(fg[..., 1:] != fg[..., :-1])
    st, en = tr[0::2], tr[1::2]
    row = st // (W - 1)
    cs, ce = st - row * (W - 1) + 1, en - row * (W - 1)
    cnt = np.bincount(row, minlength=N * H)
    ne = cnt > 0
    first_run = np.cumsum(cnt) - cnt  # index of each non-empty row's first run
    f = np.zeros(N * H, dtype=np.int64)
    l_ = np.zeros(N * H, dtype=np.int64)
    f[ne] = cs[first_run[ne]]
    l_[ne] = ce[first_run[ne] + cnt[ne] - 1]
    f, l_ = f.reshape(N, H), l_.reshape(N, H)
    single = (cnt == 1).reshape(N, H)
    ne2 = ne.reshape(N, H)
    consec = np.full((N, H), -1, dtype=np.int64)
    if H > 1:
        both = single[:, 1:] & single[:, :-1]
        d = np.maximum(np.abs(f[:, 1:] - f[:, :-1]), np.abs(l_[:, 1:] - l_[:, :-1]))
        consec[:, 1:] = np.where(both, d, -1)
    r = np.arange(H)
    above = np.maximum.accumulate(np.where(ne2, r, -4 * H - 8), axis=1)
    below = np.minimum.accumulate(np.where(ne2, r, 5 * H + 8)[:, ::-1], axis=1)[:, ::-1]
    nearest = np.where(r - above <= below - r, above, below)  # ties upwards
    nz = np.flatnonzero(cnt)  # non-empty rows, flat over [N, H]
    nz_l, cnt_l, first_l = nz.tolist(), cnt[nz].tolist(), first_run[nz].tolist()
    cs_l, ce_l = cs.tolist(), ce.tolist()
    rows = [([()] * H, [()] * H) for _ in range(N)]  # empty rows share one empty tuple
    for g, c, o in zip(nz_l, cnt_l, first_l, strict=True):
        S, E = rows[g // H]
        S[g % H], E[g % H] = cs_l[o:o + c], ce_l[o:o + c]
    kn, kr = np.nonzero(ne2[:, 1:] & ne2[:, :-1]) if H > 1 else (np.zeros(0, int), np.zeros(0, int))
    kr = kr + 1  # distance-map keys: rows r >= 1 with rows r and r-1 non-empty
    kv = consec[kn, kr]
    split = np.cumsum(np.bincount(kn, minlength=N))[:-1].tolist()
    keys, kval = np.split(kr, split), np.split(kv, split)
    ne_l, near_l, con_l = ne2.tolist(), nearest.tolist(), consec.tolist()
    f_l, l_l, mu_l = f.tolist(), l_.tolist(), (cnt > 1).reshape(N, H).tolist()
    return [(_Image(H, W, S, E, ne_l[i], near_l[i], f_l[i], l_l[i], mu_l[i]), con_l[i], keys[i].tolist(),
             kval[i].tolist()) for i, (S, E) in enumerate(rows)]


def _cut_batch(fg: np.ndarray, K: int, mode: str, min_lines: int) -> list[list[tuple[int, int, int]]]:
    """Slabs of every image of ``fg [N, H, W]`` (bool, border columns cleared).

    The cut allocates many short-lived small containers (heap entries, run lists) and no reference
    cycles; the cyclic garbage collector is paused meanwhile (it would otherwise rescan every
    long-lived object of the process many times, ~25% of the time).
    """
    was = gc.isenabled()
    gc.disable()
    try:
        if mode == "clean":
            return [_cut_image(img, consec, K, True, min_lines) for img, consec, _, _ in _prepare(fg)]
        return [_cut_fidelity(img, keys, kval, K, min_lines) for img, _, keys, kval in _prepare(fg)]
    finally:
        if was:
            gc.enable()


def _pack(results: list[list[tuple[int, int, int]]], fg: np.ndarray, K: int, device) -> Slabs:
    """Pad per-image slab lists to ``K`` and gather representative lines. ``fg [N, H, W]``."""
    N, _, W = fg.shape
    se = np.full((N, 3, K), -1, dtype=np.int64)
    line = np.zeros((N, K, W), dtype=bool)
    n = np.zeros(N, dtype=np.int64)
    for i, slabs in enumerate(results):
        n[i] = len(slabs)
        for k, (s, e, r) in enumerate(slabs):
            se[i, :, k] = (s, e, r)
            line[i, k] = fg[i, r]
    height = np.where(se[:, 0] >= 0, se[:, 1] - se[:, 0] + 1, -1)
    t = lambda a: torch.from_numpy(a).to(device)  # noqa: E731
    return Slabs(t(n), t(se[:, 0]), t(se[:, 1]), t(se[:, 2]), t(height), t(line))


def _as_fg(sil) -> tuple[np.ndarray, tuple, object]:
    """``sil [*, H, W]`` (numpy or torch) -> bool numpy ``[N, H, W]`` with border columns cleared,
    the leading dims and the output device."""
    device = sil.device if isinstance(sil, Tensor) else torch.device("cpu")
    t = torch.as_tensor(sil)
    lead, (H, W) = t.shape[:-2], t.shape[-2:]
    fg = t.reshape(-1, H, W).to(device="cpu", dtype=torch.bool).numpy().copy()
    if W:
        fg[..., 0] = fg[..., -1] = False
    return fg, lead, device


def _finish(results: list, fg: np.ndarray, K: int, lead: tuple, device) -> Slabs:
    out = _pack(results, fg, K, device)
    return Slabs(*(x.reshape(*lead, *x.shape[1:]) if x.dim() > 1 else x.reshape(lead) for x in out))


def cut_slabs(sil, K: int, mode: str = "fidelity", min_lines: int = MIN_LINES) -> Slabs:
    """Horizontal slab analysis of bool silhouettes.

    Args:
        sil: ``[*, H, W]`` bool (numpy or torch), True = foreground, ``[row, col]``.
        K: maximum slab count (``K_d = 5`` for the bank, ``K_t = 10`` for test views).
        mode: ``"fidelity"`` (released code, quirks included) or ``"clean"`` (module docstring).
        min_lines: thin-slab post-merge threshold (8 in the released code).

    Returns:
        :class:`~bishtorch.structures.Slabs` with leading dims ``[*]``, padded to ``K`` with ``-1``,
        on ``sil``'s device (CPU for numpy input). The cut itself always runs on the CPU.

    Example:
        >>> sil = torch.zeros(64, 64, dtype=torch.bool); sil[10:50, 20:40] = True
        >>> s = cut_slabs(sil, 5); s.n.shape, s.start.shape, s.line.shape
        (torch.Size([]), torch.Size([5]), torch.Size([5, 64]))
    """
    if mode not in MODES:
        raise ValueError(f"cut_slabs: mode must be one of {MODES}, got {mode!r}")
    fg, lead, device = _as_fg(sil)
    return _finish(_cut_batch(fg, K, mode, min_lines), fg, K, lead, device)


def cut_slabs_hv(sil, K: int, mode: str = "fidelity", min_lines: int = MIN_LINES) -> tuple[Slabs, Slabs]:
    """Horizontal and vertical analyses of ``sil [*, H, W]``.

    Returns:
        ``(h, v)``; ``v`` is :func:`cut_slabs` of the transposed images, so its ``start/end/rep`` are
        columns of the original and ``line[k, j]`` is pixel ``(j, rep)`` (the released code stores the
        vertical lines flipped; no distance or boundary depends on that).
    """
    if mode not in MODES:
        raise ValueError(f"cut_slabs: mode must be one of {MODES}, got {mode!r}")
    device = sil.device if isinstance(sil, Tensor) else torch.device("cpu")
    t = torch.as_tensor(sil).to(device="cpu", dtype=torch.bool)
    h = cut_slabs(t, K, mode, min_lines)
    v = cut_slabs(t.transpose(-1, -2), K, mode, min_lines)
    if not isinstance(sil, Tensor):
        return h, v
    return Slabs(*(x.to(device) for x in h)), Slabs(*(x.to(device) for x in v))
