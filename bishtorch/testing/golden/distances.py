"""Golden set ``distances``: image distances (``HausdorffImageMatch::run``, h + v) and slab pairs.

A case is one test image: its row of ``D_h``, ``D_v``, ``D`` recomputed (a) from the stored slabs and
(b) from re-cutting the stored silhouettes with :func:`~bishtorch.ops.slabs.cut_slabs_hv`, plus the
back-tracked pair lists of its ``sub_*`` pairs. All must agree exactly.
"""

from pathlib import Path

import numpy as np

from bishtorch.ops.image_distance import image_distance, slab_costs
from bishtorch.ops.slab_dp import slab_dp_backtrack
from bishtorch.ops.slabs import cut_slabs_hv
from bishtorch.testing.golden.common import GoldenSetResult
from bishtorch.testing.golden.slabs import slabs_from_npz


def _pair_mismatch(z, test, data) -> dict[int, list[str]]:
    """Test image -> descriptions of its ``sub_*`` pairs whose back-tracked lists differ."""
    bad: dict[int, list[str]] = {}
    for d in ("h", "v"):
        t, b = test[d], data[d]
        C = slab_costs(t, b)  # [T, M, Kt, Kd]
        for s, (ti, di) in enumerate(zip(z["sub_t"].tolist(), z["sub_d"].tolist(), strict=True)):
            got = slab_dp_backtrack(C[ti, di], int(t.n[ti]), int(b.n[di]))
            L = int(z[f"sub_pairs_{d}_len"][s])
            exp = [tuple(p) for p in z[f"sub_pairs_{d}"][s][:L].tolist()]
            if got != exp:
                bad.setdefault(ti, []).append(f"pairs {d} of ({ti}, {di}): got {got}, expected {exp}")
    return bad


def check_set(set_dir: Path, mode: str = "fidelity") -> GoldenSetResult:
    """Recompute every ``D`` row from stored and from re-cut slabs, and the sub-pair lists."""
    n_cases = n_agree = 0
    worst, worst_err, details = "", -1, []
    for path in sorted(Path(set_dir).glob("*.npz")):
        z = np.load(path)
        test = {d: slabs_from_npz(z, "test", d) for d in "hv"}
        data = {d: slabs_from_npz(z, "data", d) for d in "hv"}
        Kt, Kd = test["h"].start.shape[1], data["h"].start.shape[1]
        cut_t = dict(zip("hv", cut_slabs_hv(z["test_sil"], Kt, mode), strict=True))
        cut_d = dict(zip("hv", cut_slabs_hv(z["data_sil"], Kd, mode), strict=True))
        exp = {k: z[k].astype(np.int64) for k in ("D", "D_h", "D_v")}
        err = np.zeros(exp["D"].shape[0], dtype=np.int64)
        why: dict[int, list[str]] = {}
        for src, (t, d) in (("stored slabs", (test, data)), ("re-cut slabs", (cut_t, cut_d))):
            r = image_distance(t["h"], t["v"], d["h"], d["v"], mode)
            for k in ("D", "D_h", "D_v"):
                e = np.abs(getattr(r, k).numpy() - exp[k])
                err = np.maximum(err, e.max(1))
                for i in np.flatnonzero(e.max(1) > 0):
                    why.setdefault(int(i), []).append(f"{k} from {src} differs at {int((e[i] > 0).sum())} "
                                                      f"bank images (max |diff| {int(e[i].max())})")
        for i, w in _pair_mismatch(z, test, data).items():
            why.setdefault(i, []).extend(w)
        n_cases += len(err)
        n_agree += len(err) - len(why)
        for i, w in sorted(why.items()):
            details.append(f"{z['test_names'][i]}: " + "; ".join(w))
            if err[i] > worst_err or not worst:
                worst_err, worst = int(err[i]), f"{path.name}: {z['test_names'][i]}: {w[0]}"
    return GoldenSetResult("distances", n_cases, n_agree, worst, details)
