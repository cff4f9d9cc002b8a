"""Slow, literal twin of :mod:`bishtorch.ops.slabs` (fidelity mode): the prose of spec section 5 with
Python lists and dicts, one image at a time.

Persistences are float32, as the released code computes and stores them (``FLT_MAX`` stands for "+inf"):
``np.sqrt(np.float32(w)) * np.float32(d)``. ``precision="float64"`` compares doubles instead (what
:mod:`bishtorch.ops.slabs` did before; it differs from the released code on 2 of 4,080 PSB cuts).
"""

import math

import numpy as np

from bishtorch._reference.hausdorff import columns, row_distance_naive

FLT_MAX = float(np.finfo(np.float32).max)
MIN_LINES = 8


def _rep_row(rows: list[set[int]], start: int, end: int) -> int:
    """Middle row of ``[start, end]``, or the nearest non-empty row (ties upwards)."""
    r = (start + end) // 2
    for off in range(len(rows)):
        for cand in (r - off, r + off):
            if 0 <= cand < len(rows) and rows[cand]:
                return cand
    return r


def _merge(nodes: list[dict], idx: int, rows: list[set[int]], lines: list, f32: bool = True) -> None:
    """One greedy merge of node ``idx`` into a neighbour, quirks included (spec section 5.2 items 2-6)."""
    n = len(nodes)

    def alive_above(i):
        for j in range(i - 1, -1, -1):
            if not nodes[j]["merged"]:
                return j
        return 0  # clamped, even if node 0 is merged

    def alive_below(i):
        for j in range(i + 1, n):
            if not nodes[j]["merged"]:
                return j
        return None

    up = alive_above(idx)
    upprev = alive_above(up)
    below = alive_below(idx)
    below = n - 1 if below is None else below  # clamped to the last index
    belownext = alive_below(below)

    def pers(a, b):
        ra, rb = nodes[a]["rep"], nodes[b]["rep"]
        d = row_distance_naive(lines[ra], lines[rb])
        w = abs(ra - rb + 1)  # "+1" inside the abs, as in the source
        if f32:  # float32, as the source
            return float(np.sqrt(np.float32(w)) * np.float32(d))
        return math.sqrt(w) * d

    nd = nodes[idx]
    into_up = nd["up"] < nd["down"]
    t = nodes[up] if into_up else nodes[below]
    t["start"], t["end"] = min(t["start"], nd["start"]), max(t["end"], nd["end"])
    t["rep"] = _rep_row(rows, t["start"], t["end"])
    t["height"] = t["end"] - t["start"] + 1
    tgt = up if into_up else below
    if into_up:
        if up > 0:
            p = pers(tgt, upprev)
            t["up"] = p
            nodes[upprev]["down"] = p
        if below != n - 1:
            p = pers(tgt, below)
            t["down"] = p
            nodes[below]["up"] = p
        else:
            t["down"] = FLT_MAX
    else:
        if up > 0:
            p = pers(tgt, up)
            t["up"] = p
            nodes[up]["down"] = p
        else:
            t["up"] = FLT_MAX
        if below != n - 1 and belownext is not None:
            p = pers(tgt, belownext)
            t["down"] = p
            nodes[belownext]["up"] = p
    for j in (up, upprev, below, tgt) + ((belownext,) if belownext is not None else ()):
        nodes[j]["minp"] = min(nodes[j]["up"], nodes[j]["down"])
    nd["merged"] = True


def _pick(nodes: list[dict]):
    best, idx = FLT_MAX, None
    for i, nd in enumerate(nodes):
        if not nd["merged"] and nd["minp"] < best:
            best, idx = nd["minp"], i
    return idx


def cut_slabs_naive(sil, K: int, min_lines: int = MIN_LINES, precision: str = "float32") -> list[tuple[int, int, int]]:
    """Horizontal slabs of one bool silhouette ``[H, W]``, as the released code cuts them.

    ``precision``: of the persistences, ``"float32"`` (the released code) or ``"float64"``.

    Returns:
        ``(start, end, rep)`` per slab, top to bottom (possibly empty).
    """
    if precision not in ("float32", "float64"):
        raise ValueError(f"cut_slabs_naive: precision must be float32 or float64, got {precision!r}")
    f32 = precision == "float32"
    sil = np.asarray(sil, dtype=bool)
    lines = [sil[r] for r in range(sil.shape[0])]
    rows = [columns(r) for r in lines]
    dist = {r: row_distance_naive(lines[r], lines[r - 1])
            for r in range(1, len(rows)) if rows[r] and rows[r - 1]}

    def get(k):  # C++ map operator[]: an absent key reads 0 (and is inserted)
        return float(dist.setdefault(k, 0))

    keys = sorted(dist)
    nodes = []
    for i, r in enumerate(keys):
        start = r - 1 if i == 0 else r
        nodes.append(dict(start=start, end=r, rep=start, height=1, merged=False))
    for i, nd in enumerate(nodes):
        nd["up"] = FLT_MAX if i == 0 else get(nd["start"])
        last = i == len(nodes) - 1 and len(nodes) > 1  # a single node reads its down from the map
        nd["down"] = FLT_MAX if last else get(nd["end"] + 1)
        nd["minp"] = min(nd["up"], nd["down"])

    alive = len(nodes)
    while alive > K:
        idx = _pick(nodes)
        if idx is None:  # every alive node at +inf: the C++ loops forever here
            break
        _merge(nodes, idx, rows, lines, f32)
        alive -= 1

    nodes = [dict(nd, merged=False) for nd in nodes if not nd["merged"]]
    for i in sorted(range(len(nodes)), key=lambda i: nodes[i]["minp"]):
        if not nodes[i]["merged"] and nodes[i]["height"] <= min_lines:
            _merge(nodes, i, rows, lines, f32)
    return [(nd["start"], nd["end"], nd["rep"]) for nd in nodes if not nd["merged"]]
