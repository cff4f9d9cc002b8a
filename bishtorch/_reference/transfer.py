"""Slow, obvious twin of :mod:`bishtorch.ops.transfer`: a literal port of the golden transfer README.

One view at a time, plain Python loops over blocks and pixels, numpy float32 scalars for the index arithmetic,
the spiral as coded (out-of-image candidates skipped: our defined behaviour).
"""

import math

import numpy as np


def _spiral_naive(lab: np.ndarray, ii: int, jj: int) -> int:
    H, W = lab.shape
    for r in range(1, int(math.ceil(math.hypot(H, W))) + 3):
        for t in range(360):
            th = float(np.float32(t)) * math.pi / 180.0
            a = ii + math.floor(r * math.cos(th))
            b = jj + math.floor(r * math.sin(th))
            if a < 0 or b < 0 or a >= H or b >= W:
                continue
            if lab[a, b] >= 0:
                return int(lab[a, b])
    return -1


def _nearest_naive(lab: np.ndarray, ii: int, jj: int) -> int:
    fi, fj = np.nonzero(lab >= 0)  # row-major: ties go to the smallest flat index via argmin
    if fi.size == 0:
        return -1
    d2 = (fi.astype(np.int64) - ii) ** 2 + (fj.astype(np.int64) - jj) ** 2
    k = int(np.argmin(d2))
    return int(lab[fi[k], fj[k]])


def transfer_labels_naive(test_sil, data_lab, th, tv, dh, dv, pairs_h, pairs_v, mode: str = "fidelity"):
    """Transfer labels for one view.

    Args:
        test_sil: ``[H, W]`` bool test silhouette.
        data_lab: ``[H, W]`` int dataset label image, ``-1`` = background.
        th, tv, dh, dv: dicts (or objects) with ``start`` / ``end`` sequences: test h, test v, dataset h, dataset
            v slabs (v ranges = columns of the image).
        pairs_h, pairs_v: lists of ``(test slab, dataset slab)`` in the code's order.
        mode: ``"fidelity"`` (spiral) or ``"clean"`` (exact nearest foreground).

    Returns:
        ``[H, W]`` int64 labels, ``-1`` = background or uncovered.
    """
    test_sil = np.asarray(test_sil, bool)
    data_lab = np.asarray(data_lab, np.int64)
    H, W = test_sil.shape
    f = np.float32
    out = np.full((H, W), -1, np.int64)
    fill = _spiral_naive if mode == "fidelity" else _nearest_naive

    def test_range(pairs, t, b):
        a = [p[0] for p in pairs if p[1] == b]
        return min(int(t["start"][x]) for x in a), max(int(t["end"][x]) for x in a)

    seen = []
    for p in pairs_h:
        for q in pairs_v:
            key = (p[1], q[1])
            if key in seen:
                continue
            seen.append(key)
            s, e = test_range(pairs_h, th, p[1])
            cs, ce = test_range(pairs_v, tv, q[1])
            ss, se = int(dh["start"][p[1]]), int(dh["end"][p[1]])
            dcs, dce = int(dv["start"][q[1]]), int(dv["end"][q[1]])
            stretch_v = f(e - s + 1) / f(se - ss + 1)
            stretch_h = f(ce - cs + 1) / f(dce - dcs + 1)
            for i in range(s, e + 1):
                ii = int(np.floor(f(f(i - s) / stretch_v) + f(ss)))
                for j in range(cs, ce + 1):
                    if not test_sil[i, j]:
                        continue
                    jj = int(np.floor(f(f(j - cs) / stretch_h) + f(dcs)))
                    inside = 0 <= ii < H and 0 <= jj < W
                    if inside and data_lab[ii, jj] >= 0:
                        out[i, j] = data_lab[ii, jj]
                    else:
                        out[i, j] = fill(data_lab, ii, jj)
    return out
