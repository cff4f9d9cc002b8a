"""The physics check's test object: a cylinder standing on the table, and a cap on top of it as a second part."""

import numpy as np

from bishtorch.grasp.physics import Piece

__all__ = ["CENTER", "CYLINDER", "CAP"]


def _at(xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = xyz
    return T


CENTER = (0.9, 0.0, 0.06)  # a 6 cm wide, 12 cm tall cylinder standing on the table (top at z = 0)
CYLINDER = Piece(label=0, kind="cylinder", size=(0.03, 0.06), pose=_at(CENTER))
CAP = Piece(label=1, kind="box", size=(0.02, 0.02, 0.015), pose=_at((0.9, 0.0, 0.135)))  # part 1 on top
