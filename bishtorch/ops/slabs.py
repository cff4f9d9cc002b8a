"""Slab cutting of binary silhouettes (bish_spec.md section 5), batched where it can be.

All row distances between consecutive rows of a batch of images are computed in one vectorised
pass (:func:`bishtorch.ops.hausdorff.row_distance`); the greedy agglomeration is sequential and runs
on the CPU in numpy / Python, one image at a time, with a loop guard.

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

import math

import numpy as np
import torch
from torch import Tensor

from bishtorch.ops.hausdorff import BIG, RowFeatures, feature_distance, row_features
from bishtorch.structures import Slabs

FLT_MAX = float(np.finfo(np.float32).max)
"""The C++ "+inf" persistence (``FLT_MAX``)."""
MIN_LINES = 8
"""Post-merge threshold: slabs with at most this many rows are merged away."""
MODES = ("fidelity", "clean")


class _RowSet:
    """Per-row data of one analysed image for on-demand row distances (CPU, plain Python).

    A directed distance ``h(A, B)`` is the maximum of ``DT_B`` over the run endpoints of ``A`` and the
    gap midpoints of ``B`` that lie in ``A`` (``DT_B`` is piecewise linear on a run of ``A``, with
    interior maxima only at ``B``'s gap midpoints), so each row pair costs a handful of look-ups.
    """

    def __init__(self, fg: np.ndarray, bg: np.ndarray, dt_fg: np.ndarray, dt_bg: np.ndarray):
        """Args: ``[H, W]`` foreground, background class and their distance transforms."""
        self.nonempty = fg.any(1)
        self.fg, self.bg, self.dt_fg, self.dt_bg = fg, bg, dt_fg, dt_bg
        self.rows: dict = {}
        self.cache: dict[tuple[int, int], int] = {}

    @staticmethod
    def _points(mask: np.ndarray) -> tuple[list[list[int]], list[list[int]]]:
        """Run endpoints and gap midpoints of every row of bool ``mask [H, W]`` (one numpy pass)."""
        H = mask.shape[0]
        pad = np.zeros((H, 1), dtype=np.int8)
        d = np.diff(np.concatenate([pad, mask.astype(np.int8), pad], 1), axis=1)
        rs, s = np.nonzero(d == 1)
        e = np.nonzero(d == -1)[1] - 1
        pts: list[list[int]] = [[] for _ in range(H)]
        mids: list[list[int]] = [[] for _ in range(H)]
        same = np.flatnonzero(rs[1:] == rs[:-1])  # gap between run k and run k+1 of one row
        for r, x, y in zip(rs.tolist(), s.tolist(), e.tolist(), strict=True):
            pts[r] += (x, y)
        for r, m in zip(rs[same].tolist(), ((e[same] + s[same + 1]) // 2).tolist(), strict=True):
            mids[r].append(m)
        return pts, mids

    def _row(self, r: int) -> tuple:
        if not self.rows:
            self.rows["fg"] = self._points(self.fg)
            self.rows["bg"] = self._points(self.bg)
        c = self.rows.get(r)
        if c is None:
            (pf, mf), (pb, mb) = self.rows["fg"], self.rows["bg"]
            c = self.rows[r] = (pf[r], mf[r], self.dt_fg[r].tolist(), pb[r], mb[r], self.dt_bg[r].tolist())
        return c

    @staticmethod
    def _directed(pts_a, dt_a, mids_b, dt_b) -> int:
        h = max(map(dt_b.__getitem__, pts_a))
        for m in mids_b:
            if dt_a[m] == 0 and dt_b[m] > h:  # B's gap midpoint lies in A
                h = dt_b[m]
        return h

    def dist(self, a: int, b: int) -> int:
        """Bi-class distance between rows ``a`` and ``b`` (both non-empty)."""
        key = (a, b) if a < b else (b, a)
        d = self.cache.get(key)
        if d is None:
            ra, rb = self._row(a), self._row(b)
            d = max(self._directed(ra[0], ra[2], rb[1], rb[2]), self._directed(rb[0], rb[2], ra[1], ra[2]),
                    self._directed(ra[3], ra[5], rb[4], rb[5]), self._directed(rb[3], rb[5], ra[4], ra[5]))
            self.cache[key] = d
        return d

    def rep_row(self, start: int, end: int) -> int:
        """Middle row of ``[start, end]``, or the nearest non-empty row (ties upwards)."""
        r = (start + end) // 2
        H = self.nonempty.shape[0]
        for off in range(H):
            if r - off >= 0 and self.nonempty[r - off]:
                return r - off
            if r + off < H and self.nonempty[r + off]:
                return r + off
        return r


class _Nodes:
    """Slab nodes of one image as parallel Python lists (fast scalar access)."""

    def __init__(self, start, end, rep, height, up, down):
        self.start, self.end, self.rep, self.height = list(start), list(end), list(rep), list(height)
        self.up, self.down = list(up), list(down)
        self.minp = [min(u, d) for u, d in zip(self.up, self.down, strict=True)]
        self.merged = [False] * len(self.start)
        self.key = np.array(self.minp, dtype=np.float64)  # argmin key: minp, +inf once merged
        n = len(self.start)
        self.prv = [i - 1 for i in range(n)]  # nearest alive node above (-1: none)
        self.nxt = [i + 1 if i + 1 < n else -1 for i in range(n)]  # nearest alive node below (-1: none)

    def kill(self, i: int) -> None:
        """Mark node ``i`` merged and unlink it from the alive list."""
        self.merged[i] = True
        self.key[i] = np.inf
        p, q = self.prv[i], self.nxt[i]
        if p >= 0:
            self.nxt[p] = q
        if q >= 0:
            self.prv[q] = p

    def __len__(self):
        return len(self.start)

    def alive(self) -> list[int]:
        return [i for i in range(len(self)) if not self.merged[i]]

    def subset(self, idx: list[int]) -> "_Nodes":
        """A new list of the nodes ``idx`` (merged flags cleared, persistences kept)."""
        f = lambda a: [a[i] for i in idx]  # noqa: E731
        return _Nodes(f(self.start), f(self.end), f(self.rep), f(self.height), f(self.up), f(self.down))


def _merge(nodes: _Nodes, idx: int, rs: _RowSet, clean: bool) -> None:
    """Merge node ``idx`` into its up or below neighbour (spec section 5.2 items 2-6)."""
    n = len(nodes)
    merged = nodes.merged

    def above(i):  # nearest alive node above i (i alive, or the clamped node 0)
        j = nodes.prv[i] if not merged[i] else next((j for j in range(i - 1, -1, -1) if not merged[j]), -1)
        return None if j < 0 else j

    def under(i):
        j = nodes.nxt[i] if not merged[i] else next((j for j in range(i + 1, n) if not merged[j]), -1)
        return None if j < 0 else j

    up, below = above(idx), under(idx)
    if clean:
        if up is None and below is None:
            return
        into_up = below is None or (up is not None and nodes.up[idx] < nodes.down[idx])
    else:
        up = 0 if up is None else up  # clamped even if node 0 is merged
        below = n - 1 if below is None else below  # clamped to the last index (maybe idx itself)
        into_up = nodes.up[idx] < nodes.down[idx]
    upprev = None if up is None else above(up)
    belownext = None if below is None else under(below)
    if not clean:
        upprev = 0 if upprev is None else upprev

    def pers(a: int, b: int) -> float:
        ra, rb = nodes.rep[a], nodes.rep[b]
        w = abs(ra - rb) + 1 if clean else abs(ra - rb + 1)  # the source puts the "+1" inside
        return math.sqrt(w) * rs.dist(ra, rb)  # double, not rounded to float32 (see module docstring)

    t = up if into_up else below
    nodes.start[t] = min(nodes.start[t], nodes.start[idx])
    nodes.end[t] = max(nodes.end[t], nodes.end[idx])
    nodes.rep[t] = rs.rep_row(nodes.start[t], nodes.end[t])
    nodes.height[t] = nodes.end[t] - nodes.start[t] + 1
    touched = [t]
    if into_up:
        nb_up, nb_down = upprev, below
        do_up = upprev is not None if clean else up > 0
        do_down = below is not None if clean else below != n - 1
        if not clean and not do_down:
            nodes.down[t] = FLT_MAX
    else:
        nb_up, nb_down = up, belownext
        do_up = up is not None if clean else up > 0
        if not clean and not do_up:
            nodes.up[t] = FLT_MAX
        do_down = belownext is not None if clean else (below != n - 1 and belownext is not None)
    if clean and nb_up is None:
        nodes.up[t] = FLT_MAX
    if clean and nb_down is None:
        nodes.down[t] = FLT_MAX
    if do_up:
        p = pers(t, nb_up)
        nodes.up[t] = nodes.down[nb_up] = p
        touched.append(nb_up)
    if do_down:
        p = pers(t, nb_down)
        nodes.down[t] = nodes.up[nb_down] = p
        touched.append(nb_down)
    for j in touched:
        nodes.minp[j] = min(nodes.up[j], nodes.down[j])
        if not merged[j]:  # a clamped neighbour may be a merged node: it stays unpickable
            nodes.key[j] = nodes.minp[j]
    nodes.kill(idx)


def _initial_nodes(consec: np.ndarray, rs: _RowSet, clean: bool) -> _Nodes:
    """One node per distance-map key (spec section 5.1).

    Args:
        consec: ``[H]`` int, ``consec[r] = d(row r, row r-1)`` where both rows are non-empty.
    """
    ne = rs.nonempty
    H = ne.shape[0]
    has = np.zeros(H, dtype=bool)
    has[1:] = ne[1:] & ne[:-1]
    keys = np.flatnonzero(has).tolist()
    if clean:  # every component's first row gets a node too
        firsts = np.flatnonzero(ne & ~np.concatenate([[False], ne[:-1]])).tolist()
        lone = [r for r in firsts if not (r + 1 < H and has[r + 1])]  # 1-row components
        keys = sorted(set(keys) | set(lone))
    if clean:  # a component's first row joins the node of its second row
        start = [r - 1 if has[r] and (r == 1 or not ne[r - 2]) else r for r in keys]
    else:  # only the very first node covers the row above its key
        start = [r - 1 if i == 0 else r for i, r in enumerate(keys)]
    end = list(keys)

    def dist_at(k: int) -> float:  # C++ map operator[]: absent keys read 0
        if 0 <= k < H and has[k]:
            return float(consec[k])
        if not clean or not (0 < k < H):
            return 0.0
        a = next((r for r in range(k - 1, -1, -1) if ne[r]), None)
        b = next((r for r in range(k, H) if ne[r]), None)
        return FLT_MAX if a is None or b is None else float(rs.dist(a, b))

    n = len(keys)
    up = [FLT_MAX if i == 0 else dist_at(start[i]) for i in range(n)]
    down = [FLT_MAX if (i == n - 1 and (n > 1 or clean)) else dist_at(end[i] + 1) for i in range(n)]
    height = [e - st + 1 for st, e in zip(start, end, strict=True)] if clean else [1] * n  # code: 1
    return _Nodes(start, end, start, height, up, down)


def cut_slabs_image(rs: "_RowSet", consec: np.ndarray, K: int, mode: str = "fidelity",
                    min_lines: int = MIN_LINES) -> list[tuple[int, int, int]]:
    """Slabs of one analysed image (its rows), greedy merge then thin-slab post-merge.

    Args:
        rs: the image's rows (:class:`_RowSet`).
        consec: ``[H]`` int consecutive-row distances (``consec[r] = d(row r, row r-1)``; other
            entries ignored).
        K: maximum number of slabs.
        mode: ``"fidelity"`` or ``"clean"``.
        min_lines: post-merge threshold.

    Returns:
        ``(start, end, rep)`` per slab, top to bottom.
    """
    clean = mode == "clean"
    nodes = _initial_nodes(consec, rs, clean)
    for _ in range(max(0, len(nodes) - K)):  # each step removes one alive node
        idx = int(np.argmin(nodes.key))  # first index on ties
        if not nodes.key[idx] < FLT_MAX:  # every alive node at +inf: the C++ loops forever here
            break
        _merge(nodes, idx, rs, clean)
    nodes = nodes.subset(nodes.alive())
    order = sorted(range(len(nodes)), key=lambda i: nodes.minp[i])  # stable
    for i in order:
        if not nodes.merged[i] and nodes.height[i] <= min_lines:
            _merge(nodes, i, rs, clean)
    return [(nodes.start[i], nodes.end[i], nodes.rep[i]) for i in nodes.alive()]


def _dt_np(mask: np.ndarray) -> np.ndarray:
    """numpy twin of :func:`~bishtorch.ops.hausdorff.distance_transform_1d` (int32, ``BIG`` if empty)."""
    x = np.arange(mask.shape[-1], dtype=np.int32)
    left = np.maximum.accumulate(np.where(mask, x, -BIG), axis=-1)
    left_f = np.maximum.accumulate(np.where(mask[..., ::-1], x, -BIG), axis=-1)
    return np.minimum(x - left, (x - left_f)[..., ::-1]).clip(max=BIG)


def _features_consec_np(sil: np.ndarray):
    """Row features and consecutive-row distances of ``sil [N, H, W]`` in one numpy pass.

    Returns:
        fg, bg (bool), dt_fg, dt_bg (int16) ``[N, H, W]`` and ``consec [N, H]`` int32 with
        ``consec[:, r] = d(row r, row r-1)`` (:data:`BIG` where a row is empty, and at ``r = 0``).
    """
    fg = sil.astype(bool, copy=True)
    fg[..., 0] = fg[..., -1] = False
    W = fg.shape[-1]
    x = np.arange(W)
    any_fg = fg.any(-1, keepdims=True)
    first = np.where(fg, x, W).min(-1, keepdims=True)
    last = np.where(fg, x, -1).max(-1, keepdims=True)
    bg = ~fg & (x >= first - 1) & (x <= last + 1) & any_fg
    dt_fg, dt_bg = _dt_np(fg).astype(np.int16), _dt_np(bg).astype(np.int16)

    def directed(mask, dt):
        return np.where(mask, dt, -1).max(-1)

    a, b = (slice(None), slice(1, None)), (slice(None), slice(None, -1))
    d = np.maximum.reduce([directed(fg[a], dt_fg[b]), directed(fg[b], dt_fg[a]),
                           directed(bg[a], dt_bg[b]), directed(bg[b], dt_bg[a])]).astype(np.int32)
    consec = np.full(fg.shape[:2], BIG, dtype=np.int32)
    consec[:, 1:] = np.where(any_fg[:, 1:, 0] & any_fg[:, :-1, 0], d, BIG)
    return fg, bg, dt_fg, dt_bg, consec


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


def cut_slabs(sil, K: int, mode: str = "fidelity", min_lines: int = MIN_LINES) -> Slabs:
    """Horizontal slab analysis of bool silhouettes.

    Args:
        sil: ``[*, H, W]`` bool (numpy or torch), True = foreground, ``[row, col]``.
        K: maximum slab count (``K_d = 5`` for the bank, ``K_t = 10`` for test views).
        mode: ``"fidelity"`` (released code, quirks included) or ``"clean"`` (module docstring).
        min_lines: thin-slab post-merge threshold (8 in the released code).

    Returns:
        :class:`~bishtorch.structures.Slabs` with leading dims ``[*]``, padded to ``K`` with ``-1``,
        on ``sil``'s device (CPU for numpy input).

    Example:
        >>> sil = torch.zeros(64, 64, dtype=torch.bool); sil[10:50, 20:40] = True
        >>> s = cut_slabs(sil, 5); s.n.shape, s.start.shape, s.line.shape
        (torch.Size([]), torch.Size([5]), torch.Size([5, 64]))
    """
    if mode not in MODES:
        raise ValueError(f"cut_slabs: mode must be one of {MODES}, got {mode!r}")
    device = sil.device if isinstance(sil, Tensor) else torch.device("cpu")
    t = torch.as_tensor(sil).to(torch.bool)
    lead, (H, W) = t.shape[:-2], t.shape[-2:]
    if t.device.type == "cpu":  # numpy: single-threaded, no intra-op thread overhead on small images
        fg, bg, dt_fg, dt_bg, consec = _features_consec_np(t.reshape(-1, H, W).numpy())
    else:
        feats = row_features(t.reshape(-1, H, W))  # [N, H, W] each, one vectorised pass
        consec = torch.full(feats.empty.shape, BIG, dtype=torch.int32, device=t.device)  # [N, H]
        if H > 1:
            consec[:, 1:] = feature_distance(RowFeatures(*(x[:, 1:] for x in feats)),
                                             RowFeatures(*(x[:, :-1] for x in feats)))
        fg, bg, dt_fg, dt_bg = (x.cpu().numpy() for x in feats[:4])
        consec = consec.cpu().numpy()
    results = [cut_slabs_image(_RowSet(fg[i], bg[i], dt_fg[i], dt_bg[i]), consec[i], K, mode, min_lines)
               for i in range(fg.shape[0])]
    out = _pack(results, fg, K, device)
    return Slabs(*(x.reshape(*lead, *x.shape[1:]) if x.dim() > 1 else x.reshape(lead) for x in out))


def cut_slabs_hv(sil, K: int, mode: str = "fidelity", min_lines: int = MIN_LINES) -> tuple[Slabs, Slabs]:
    """Horizontal and vertical analyses of ``sil [*, H, W]``.

    Returns:
        ``(h, v)``; ``v`` is :func:`cut_slabs` of the transposed images, so its ``start/end/rep`` are
        columns of the original and ``line[k, j]`` is pixel ``(j, rep)`` (the released code stores the
        vertical lines flipped; no distance or boundary depends on that).
    """
    t = torch.as_tensor(sil)
    h = cut_slabs(sil, K, mode, min_lines)
    v = cut_slabs(t.transpose(-1, -2), K, mode, min_lines)
    if not isinstance(sil, Tensor):
        return h, v
    return h, Slabs(*(x.to(sil.device) for x in v))
