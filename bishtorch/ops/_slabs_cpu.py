"""Numba CPU kernel of :func:`bishtorch.ops.slabs.cut_slabs` (``backend="numba"``).

The same slabs as the Python path (:mod:`bishtorch.ops._slab_merge`) and the naive twin
(:mod:`bishtorch._reference.slabs`), as plain loops over a batch of analysed images:

* row distances (spec section 4.1): two single-run rows ``[a1, a2]``, ``[b1, b2]`` are
  ``max(|a1 - b1|, |a2 - b2|)`` apart; every other pair is the maximum of the four directed terms read from
  the 1-D distance transforms of both rows' foreground and background class (computed once per row, lazily),
  over the columns ``[min first - 1, max last + 1]`` (the only ones where either row has a class);
* initial nodes (section 5.1) and the greedy merge with thin-slab post-merge (5.2, 5.3) follow
  :func:`bishtorch.ops._slab_merge._agglomerate` line for line, with a linear argmin (first index on ties)
  in place of its heap.

Persistences: ``f32`` (fidelity mode) computes and stores them as the released code does, in float32:
``float32(float32(sqrt(w)) * d)``; the doubles of the arrays then only ever hold float32 values, so every
comparison is the float32 comparison. Otherwise (clean mode) they are doubles, ``sqrt(w) * d``.
"""

import math

import numpy as np
from numba import njit

__all__ = ["cut_batch"]

FLT_MAX = float(np.finfo(np.float32).max)
_FAR = 1 << 20  # farther than any column
_CAP = 1 << 14  # distance-transform cap (int16 storage; a class column is never farther than the width)


@njit(cache=True, nogil=True)
def _ensure_dt(fg, r, lo, hi, have, cls):
    """Row ``r``'s class masks and distance transforms, once: ``cls[0, r]`` foreground mask, ``cls[1, r]``
    background-class mask (0/1), ``cls[2, r]`` / ``cls[3, r]`` distance transforms of the two classes."""
    if have[r]:
        return
    have[r] = True
    W = fg.shape[1]
    f, l_ = lo[r], hi[r]
    mf, mb, dtf, dtb = cls[0, r], cls[1, r], cls[2, r], cls[3, r]
    lf, lb = -_FAR, -_FAR
    for x in range(W):
        m = fg[r, x]
        b = not m and f - 1 <= x <= l_ + 1
        mf[x], mb[x] = m, b
        if m:
            lf = x
        if b:
            lb = x
        dtf[x] = min(x - lf, _CAP)
        dtb[x] = min(x - lb, _CAP)
    nf, nb = _FAR + W, _FAR + W
    for x in range(W - 1, -1, -1):
        if mf[x]:
            nf = x
        if mb[x]:
            nb = x
        dtf[x] = min(dtf[x], nf - x)
        dtb[x] = min(dtb[x], nb - x)


@njit(cache=True, nogil=True)
def _dist(fg, a, b, lo, hi, single, have, cls):
    """Bi-class distance of the non-empty rows ``a`` and ``b`` of ``fg [H, W]``: the maximum over the columns
    ``x`` where either row has a class of ``max(F_a DTF_b + B_a DTB_b, F_b DTF_a + B_b DTB_a)`` (the classes are
    disjoint masks, so each sum is the directed term at ``x``; branch-free, vectorized)."""
    if single[a] and single[b]:
        d, e = abs(lo[a] - lo[b]), abs(hi[a] - hi[b])
        return d if d > e else e
    _ensure_dt(fg, a, lo, hi, have, cls)
    _ensure_dt(fg, b, lo, hi, have, cls)
    x0 = (lo[a] if lo[a] < lo[b] else lo[b]) - 1
    x1 = (hi[a] if hi[a] > hi[b] else hi[b]) + 2
    fa, ba, ta, ua = cls[0, a, x0:x1], cls[1, a, x0:x1], cls[2, a, x0:x1], cls[3, a, x0:x1]
    fb, bb, tb, ub = cls[0, b, x0:x1], cls[1, b, x0:x1], cls[2, b, x0:x1], cls[3, b, x0:x1]
    h = 0
    for x in range(x1 - x0):
        v = max(fa[x] * tb[x] + ba[x] * ub[x], fb[x] * ta[x] + bb[x] * ua[x])
        h = max(h, v)
    return h


@njit(cache=True, nogil=True)
def _pers(w, d, f32):
    """Persistence ``sqrt(w) * d``: float32 as the released code (``f32``), else double."""
    if f32:
        return float(np.float32(float(np.float32(math.sqrt(w))) * d))
    return math.sqrt(w) * d


@njit(cache=True, nogil=True)
def _merge(idx, n, start, end, rep, height, up, down, minp, merged, prv, nxt, nearest, clean, f32,
           fg, lo, hi, single, have, cls):
    """Merge node ``idx`` of the ``n``-node list into a neighbour (spec section 5.2 items 2-6)."""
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
    upprev = -1
    if up_ >= 0:
        if merged[up_]:  # only a clamped node 0
            for j in range(up_ - 1, -1, -1):
                if not merged[j]:
                    upprev = j
                    break
        else:
            upprev = prv[up_]
    belownext = -1
    if below >= 0:
        if merged[below]:  # only a clamped last node
            for j in range(below + 1, n):
                if not merged[j]:
                    belownext = j
                    break
        else:
            belownext = nxt[below]
    if not clean and upprev < 0:
        upprev = 0
    t = up_ if into_up else below
    s = start[t] if start[t] < start[idx] else start[idx]
    e = end[t] if end[t] > end[idx] else end[idx]
    start[t], end[t], height[t] = s, e, e - s + 1
    rt = nearest[(s + e) // 2]
    rep[t] = rt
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
        p = _pers(w, _dist(fg, rt, rb, lo, hi, single, have, cls), f32)
        up[t] = p
        down[nb_up] = p
    if do_down:
        rb = rep[nb_down]
        w = abs(rt - rb) + 1 if clean else abs(rt - rb + 1)
        p = _pers(w, _dist(fg, rt, rb, lo, hi, single, have, cls), f32)
        down[t] = p
        up[nb_down] = p
    minp[t] = min(up[t], down[t])
    if do_up:
        minp[nb_up] = min(up[nb_up], down[nb_up])
    if do_down:
        minp[nb_down] = min(up[nb_down], down[nb_down])
    merged[idx] = True  # unlink idx from the alive list
    p_, q_ = prv[idx], nxt[idx]
    if p_ >= 0:
        nxt[p_] = q_
    if q_ >= 0:
        prv[q_] = p_


@njit(cache=True, nogil=True)
def _relink(n, merged, prv, nxt):
    for i in range(n):
        merged[i] = False
        prv[i] = i - 1
        nxt[i] = i + 1
    if n:
        nxt[n - 1] = -1


@njit(cache=True, nogil=True)
def _dist_at(k, H, ne, consec, clean, fg, lo, hi, single, have, cls):
    """The distance map at key ``k``: absent keys read 0 (fidelity) or bridge the gap (clean)."""
    if 0 < k < H and ne[k] and ne[k - 1]:
        return float(consec[k])
    if not clean or not (0 < k < H):
        return 0.0
    a = -1
    for r in range(k - 1, -1, -1):
        if ne[r]:
            a = r
            break
    b = -1
    for r in range(k, H):
        if ne[r]:
            b = r
            break
    if a < 0 or b < 0:
        return FLT_MAX
    return float(_dist(fg, a, b, lo, hi, single, have, cls))


@njit(cache=True, nogil=True)
def _cut_one(fg, K, clean, f32, min_lines, out, lo, hi, single, ne, have, cls):
    """Slabs of one analysed image ``fg [H, W]`` (bool, border columns cleared) into ``out [3, K]``;
    returns their count. The other arguments are work arrays (``[H]``, ``cls [4, H, W]``, see :func:`_ensure_dt`)."""
    H, W = fg.shape
    for r in range(H):
        row = fg[r]
        runs = 0
        for x in range(1, W):  # run starts (column 0 is cleared); branch-free, vectorized
            runs += row[x] > row[x - 1]
        ne[r] = runs > 0
        single[r] = runs == 1
        f, l_ = -1, -1
        if runs:
            f = 1
            while not row[f]:
                f += 1
            l_ = W - 2
            while not row[l_]:
                l_ -= 1
        lo[r], hi[r] = f, l_
    nearest = np.zeros(H, np.int64)  # nearest non-empty row, ties upwards
    above = -4 * H - 8
    for r in range(H):
        if ne[r]:
            above = r
        nearest[r] = above
    below = 5 * H + 8
    for r in range(H - 1, -1, -1):
        if ne[r]:
            below = r
        if below - r < r - nearest[r]:
            nearest[r] = below
    have[:] = False
    consec = np.zeros(H, np.int64)
    for r in range(1, H):
        if ne[r] and ne[r - 1]:
            consec[r] = _dist(fg, r - 1, r, lo, hi, single, have, cls)
    # initial nodes (spec section 5.1)
    start = np.empty(H, np.int64)
    end = np.empty(H, np.int64)
    n = 0
    for r in range(H):
        key = r >= 1 and ne[r] and ne[r - 1]
        if key:
            end[n] = r
            if clean:
                start[n] = r - 1 if (r == 1 or not ne[r - 2]) else r
            else:
                start[n] = r - 1 if n == 0 else r  # only the very first node covers the row above
            n += 1
        elif clean and ne[r] and not (r > 0 and ne[r - 1]) and not (r + 1 < H and ne[r + 1]):
            start[n] = end[n] = r  # a lone row (clean mode: every component's first row gets a node)
            n += 1
    if n == 0:
        return 0
    up = np.empty(n, np.float64)
    down = np.empty(n, np.float64)
    height = np.empty(n, np.int64)
    rep = np.empty(n, np.int64)
    for i in range(n):
        up[i] = FLT_MAX if i == 0 else _dist_at(start[i], H, ne, consec, clean, fg, lo, hi, single, have, cls)
        if i == n - 1 and (n > 1 or clean):
            down[i] = FLT_MAX
        else:
            down[i] = _dist_at(end[i] + 1, H, ne, consec, clean, fg, lo, hi, single, have, cls)
        height[i] = end[i] - start[i] + 1 if clean else 1  # the code stores 1
        rep[i] = start[i]
    minp = np.minimum(up, down)
    merged = np.zeros(n, np.bool_)
    prv = np.empty(n, np.int64)
    nxt = np.empty(n, np.int64)
    _relink(n, merged, prv, nxt)
    for _ in range(n - K):  # greedy merges (spec section 5.2); each removes at most one alive node
        idx, best = -1, 0.0
        for i in range(n):  # the alive node of smallest min-persistence, first index on ties
            if not merged[i] and (idx < 0 or minp[i] < best):
                idx, best = i, minp[i]
        if idx < 0 or not best < FLT_MAX:  # every alive node at +inf: the C++ loops forever here
            break
        _merge(idx, n, start, end, rep, height, up, down, minp, merged, prv, nxt, nearest, clean, f32,
               fg, lo, hi, single, have, cls)
    m = 0  # thin-slab post-merge (section 5.3) on the survivors, merged flags cleared
    for i in range(n):
        if not merged[i]:
            start[m], end[m], rep[m], height[m], up[m], down[m] = start[i], end[i], rep[i], height[i], up[i], down[i]
            m += 1
    n = m
    for i in range(n):
        minp[i] = min(up[i], down[i])
    _relink(n, merged, prv, nxt)
    order = np.argsort(minp[:n], kind="mergesort")  # stable
    for i in order:
        if not merged[i] and height[i] <= min_lines:
            _merge(i, n, start, end, rep, height, up, down, minp, merged, prv, nxt, nearest, clean, f32,
                   fg, lo, hi, single, have, cls)
    k = 0
    for i in range(n):
        if not merged[i]:
            if k < out.shape[1]:  # more than K only if the greedy loop stopped early (the caller raises)
                out[0, k], out[1, k], out[2, k] = start[i], end[i], rep[i]
            k += 1
    return k


@njit(cache=True, nogil=True)
def cut_batch(sil, K, clean, f32, min_lines, transpose, count, se, line):
    """Slabs of every image of ``sil [N, H, W]`` (bool), horizontal or (``transpose``) vertical analysis.

    Each image is copied (transposed for the vertical analysis) into a work image with its two border columns
    cleared, cut, and the representative rows of its slabs are gathered.

    Args:
        K: maximum slab count; clean: clean mode; f32: float32 persistences (fidelity: the released code's).
        min_lines: thin-slab post-merge threshold.
        count: ``[N]`` int64 output, the slab counts.
        se: ``[N, 3, K]`` int64 output, ``(start, end, rep)`` of each slab, ``-1`` padding (preset by the caller).
        line: ``[N, K, W']`` bool output (preset False), the representative rows (``W' = H`` when ``transpose``).
    """
    N = sil.shape[0]
    H, W = (sil.shape[2], sil.shape[1]) if transpose else (sil.shape[1], sil.shape[2])
    g = np.empty((H, W), np.uint8)  # 0 / 1
    lo = np.zeros(H, np.int64)
    hi = np.zeros(H, np.int64)
    single = np.zeros(H, np.bool_)
    ne = np.zeros(H, np.bool_)
    have = np.zeros(H, np.bool_)
    cls = np.empty((4, H, W), np.int16)
    for i in range(N):
        if transpose:
            for r in range(H):
                for x in range(W):
                    g[r, x] = sil[i, x, r]
        else:
            g[:, :] = sil[i]
        g[:, 0] = 0
        g[:, W - 1] = 0
        count[i] = n = _cut_one(g, K, clean, f32, min_lines, se[i], lo, hi, single, ne, have, cls)
        for k in range(min(n, K)):
            for x in range(W):
                line[i, k, x] = g[se[i, 2, k], x] != 0
