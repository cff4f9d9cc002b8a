"""Golden set ``slabs``: slab cutting (``HausdorffImageSimplify::run``), every stored K, h and v.

A case is one image with all its stored ``K`` values and both directions. The golden vertical lines
are in the released code's flipped coordinates (``line[k, j] = G[W-1-j, rep]``); they are flipped
back to our transpose convention on reading.
"""

import re
from pathlib import Path

import numpy as np
import torch

from bishtorch.ops.slabs import cut_slabs
from bishtorch.structures import Slabs
from bishtorch.testing.golden.common import GoldenSetResult

FIELDS = ("n", "start", "end", "rep", "height", "line")


def slabs_from_npz(z, prefix: str, direction: str) -> Slabs:
    """Read ``{prefix}_{direction}_{field}`` arrays as :class:`Slabs` (vertical lines un-flipped)."""
    g = {f: torch.from_numpy(np.asarray(z[f"{prefix}_{direction}_{f}"])) for f in FIELDS}
    line = g["line"].flip(-1) if direction == "v" else g["line"]
    return Slabs(*(g[f].to(torch.int64) for f in FIELDS[:-1]), line.to(torch.bool))


def slab_mismatch(got: Slabs, exp: Slabs) -> np.ndarray:
    """``[N]`` bool, True where any field of an image differs."""
    bad = got.n != exp.n
    for f in FIELDS[1:]:
        a, b = getattr(got, f), getattr(exp, f)
        bad |= (a != b).reshape(a.shape[0], -1).any(1)
    return bad.numpy()


def _ks(z) -> list[int]:
    return sorted({int(m.group(1)) for k in z.files if (m := re.fullmatch(r"K(\d+)_h_n", k))})


def check_set(set_dir: Path, mode: str = "fidelity") -> GoldenSetResult:
    """Re-cut every stored silhouette and compare slabs field by field."""
    n_cases = n_agree = 0
    worst, details = "", []
    for path in sorted(Path(set_dir).glob("*.npz")):
        z = np.load(path)
        sil = torch.from_numpy(z["sil"])
        bad = np.zeros(sil.shape[0], dtype=bool)
        why: dict[int, list[str]] = {}
        for K in _ks(z):
            for d, img in (("h", sil), ("v", sil.transpose(-1, -2))):
                miss = slab_mismatch(cut_slabs(img, K, mode), slabs_from_npz(z, f"K{K}", d))
                for i in np.flatnonzero(miss):
                    why.setdefault(int(i), []).append(f"K={K} {d}")
                bad |= miss
        n_cases += len(bad)
        n_agree += int((~bad).sum())
        for i, w in why.items():
            details.append(f"{z['names'][i]}: differs at {', '.join(w)}")
        if why and not worst:
            i = max(why, key=lambda i: len(why[i]))
            worst = f"{path.name}: {z['names'][i]} differs at {', '.join(why[i])}"
    return GoldenSetResult("slabs", n_cases, n_agree, worst, details)
