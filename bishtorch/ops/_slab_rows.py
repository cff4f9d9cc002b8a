"""Rows of an analysed image as foreground runs, and exact run-based row distances (slab cutting, Python path).

The Python path of :mod:`bishtorch.ops.slabs` (used where numba is absent or ``backend="python"``): one numpy
pass over the whole batch finds every row's foreground runs, the nearest non-empty row of every row
(representative rows) and the consecutive-row distances of single-run row pairs (:func:`_prepare`). Row
distances are run based and exact (same values as :mod:`bishtorch.ops.hausdorff`): two single-run rows are
``max(|a1 - b1|, |a2 - b2|)`` apart; rows with equal run counts often resolve by run-to-run matching
(:func:`_aligned`); the rest read small ``bytes`` distance transforms built once per multi-run row
(:func:`_row_detail`); results are cached per image (:class:`_Image`).
"""

import numpy as np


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
