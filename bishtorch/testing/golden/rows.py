"""Golden set ``rows``: the 1-D bi-class Hausdorff distance (``HausdorffDist::computeDist``).

A case is one row pair. The distance has no quirks, so both modes are checked the same way.
"""

from pathlib import Path

import numpy as np
import torch

from bishtorch.ops.hausdorff import row_distance
from bishtorch.testing.golden.common import GoldenSetResult


def check_set(set_dir: Path, mode: str = "fidelity") -> GoldenSetResult:
    """Compare :func:`~bishtorch.ops.hausdorff.row_distance` with ``dist`` of every ``*.npz`` pair."""
    n_cases = n_agree = 0
    worst, worst_err = "", -1
    for path in sorted(Path(set_dir).glob("*.npz")):
        z = np.load(path)
        got = row_distance(torch.from_numpy(z["A"]), torch.from_numpy(z["B"])).numpy()
        exp = z["dist"]
        err = np.abs(got.astype(np.int64) - exp)
        n_cases += len(exp)
        n_agree += int((err == 0).sum())
        k = int(err.argmax()) if len(err) else 0
        if len(err) and err[k] > 0 and err[k] > worst_err:
            worst_err = int(err[k])
            worst = f"{path.name}[{k}] ({z['source'][k]}): got {int(got[k])}, expected {int(exp[k])}"
    return GoldenSetResult("rows", n_cases, n_agree, worst)
