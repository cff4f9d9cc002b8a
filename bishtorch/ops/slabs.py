"""Slab cutting of binary silhouettes (bish_spec.md section 5), batched over images.

Implementations (``backend``), all on the CPU (input on another device is copied there and the slabs are
returned on the input's device; the cut is a sequential greedy merge per image, which has no tensor form):

* ``"numba"``: a compiled loop over the batch, :mod:`bishtorch.ops._slabs_cpu`;
* ``"python"``: numpy run extraction plus plain-Python merging, :mod:`bishtorch.ops._slab_rows` (row runs,
  run-based row distances) and :mod:`bishtorch.ops._slab_merge` (the greedy merge), used where numba is
  absent;
* ``"auto"`` (default): numba when it is installed, for every input device (both paths run on the CPU).

Both give the same slabs as the naive twin :func:`bishtorch._reference.slabs.cut_slabs_naive` (tests).

Modes:

* ``"fidelity"`` reproduces the released C++ (``HausdorffImageSimplify::run``) exactly, quirks included:
  an absent distance-map key reads 0 (the last row of a component merges across an empty gap
  first), a component's first row after an empty row is in no node, missing neighbours are clamped
  to node 0 / the last node even when those are merged, the "+1" sits inside the absolute value of
  the persistence weight, some neighbour updates are skipped at the list ends, a last node that
  merges downwards merges into itself (its rows leave every slab), thin-slab post-merge of nodes
  with ``<= 8`` rows, zero-slab outputs. The C++ would loop forever when every alive node has
  infinite persistence; here the greedy loop stops instead (never hit by the golden inputs).
  Persistences are computed and stored in float32 as the released code does (``sqrtf(w) * d``, see
  :func:`bishtorch.ops._slab_merge.persistence`): comparing doubles instead orders mathematically equal
  weights such as ``sqrt(18) * 22`` and ``sqrt(8) * 33`` by their double rounding and disagrees with the
  released code on 2 of 4,080 PSB cuts.
* ``"clean"`` changes exactly these: distances across an empty gap are computed between the two
  nearest non-empty rows instead of reading 0; every component's first row belongs to a node;
  missing neighbours are absent, not clamped (a node merges towards the side that exists, and the
  only alive node is never merged); the persistence weight is ``sqrt(|Δ| + 1)``, in double precision;
  neighbour persistences are always updated after a merge; a non-empty silhouette keeps at least one slab
  (a 1-row shape gets one 1-row slab). Clean-mode slabs are disjoint, ordered and cover every
  non-empty row between the first and the last.
"""

import importlib.util
from typing import Generic, NamedTuple, TypeVar

import numpy as np
import torch
from torch import Tensor

from bishtorch.checks import check_int_arg, check_tensor
from bishtorch.errors import InputError
from bishtorch.ops._slab_merge import _cut_batch
from bishtorch.structures import Slabs

MIN_LINES = 8
"""Post-merge threshold: slabs with at most this many rows are merged away."""
MODES = ("fidelity", "clean")
BACKENDS = ("auto", "numba", "python")
HAVE_NUMBA = importlib.util.find_spec("numba") is not None


T = TypeVar("T")


class HV(NamedTuple, Generic[T]):
    """A horizontal and a vertical value of the same views (back-tracked pairs, DP costs, cost matrices).

    Attributes:
        h: the value of the horizontal analysis (rows).
        v: the value of the vertical analysis (columns, the transposed images).
    """

    h: T
    v: T


class SlabsHV(NamedTuple):
    """Horizontal and vertical slabs of the same images (unpacks as ``h, v``).

    Attributes:
        h: :class:`~bishtorch.structures.Slabs` of the rows.
        v: :class:`~bishtorch.structures.Slabs` of the columns (the transposed images).
    """

    h: Slabs
    v: Slabs

    def to(self, device) -> "SlabsHV":
        """Both directions on ``device``."""
        return SlabsHV(*(Slabs(*(x.to(device) for x in s)) for s in self))


def _check(mode: str, backend: str) -> bool:
    """Validate ``mode`` and ``backend``; whether the numba kernel runs."""
    if mode not in MODES:
        raise InputError(f"cut_slabs: mode must be one of {MODES}, got {mode!r}")
    if backend not in BACKENDS:
        raise ValueError(f"cut_slabs: backend must be one of {BACKENDS}, got {backend!r}")
    return backend == "numba" or (backend == "auto" and HAVE_NUMBA)


def _outputs(N: int, K: int, W: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empty ``(n [N], se [N, 3, K], line [N, K, W])``: no slab, ``-1`` padding, False lines."""
    return np.zeros(N, dtype=np.int64), np.full((N, 3, K), -1, dtype=np.int64), np.zeros((N, K, W), dtype=bool)


def _cut_numba(sil: np.ndarray, K: int, mode: str, min_lines: int, transpose: bool = False) -> tuple:
    """``(n [N], se [N, 3, K], line [N, K, W'])`` of ``sil [N, H, W]`` (bool; its transposes when ``transpose``)
    by the numba kernel."""
    from bishtorch.ops._slabs_cpu import cut_batch

    N, H, W = sil.shape
    if transpose:
        H, W = W, H
    n, se, line = _outputs(N, K, W)
    if N and H and W >= 2:
        if W >= 2**14:
            raise ValueError(f"cut_slabs: the numba kernel handles images narrower than 16384 pixels, got {W}")
        cut_batch(sil, K, mode == "clean", mode == "fidelity", min_lines, transpose, n, se, line)
    if (n > K).any():
        raise RuntimeError(f"cut_slabs: more than K={K} slabs left (greedy loop stopped early)")
    return n, se, line


def _cut_python(sil: np.ndarray, K: int, mode: str, min_lines: int, transpose: bool = False) -> tuple:
    """``(n [N], se [N, 3, K], line [N, K, W'])`` of ``sil [N, H, W]`` by the Python path."""
    fg = np.ascontiguousarray(sil.transpose(0, 2, 1) if transpose else sil, dtype=bool).copy()
    N, _, W = fg.shape
    if W:
        fg[..., 0] = fg[..., -1] = False
    n, se, line = _outputs(N, K, W)
    for i, slabs in enumerate(_cut_batch(fg, K, mode, min_lines)):
        n[i] = len(slabs)
        if slabs:
            se[i, :, :len(slabs)] = np.asarray(slabs, dtype=np.int64).T
            line[i, :len(slabs)] = fg[i, se[i, 2, :len(slabs)]]
    return n, se, line


def _as_numpy(sil, K: int, min_lines: int) -> tuple[np.ndarray, tuple]:
    """``sil [*, H, W]`` (numpy or torch, any device) -> bool CPU numpy ``[N, H, W]`` and the leading dims; the
    door's checks (bool or 0 / 1 silhouettes of at least two dims, ``K >= 1``, ``min_lines >= 0``)."""
    t = check_tensor("sil", sil, ("*", "H", "W"), "bool")
    if 0 in t.shape[-2:]:
        raise InputError(f"sil: expected images of at least 1 x 1 pixels, got shape {list(t.shape)}")
    check_int_arg("K", K, 1)
    check_int_arg("min_lines", min_lines, 0)
    lead, (H, W) = t.shape[:-2], t.shape[-2:]
    return np.ascontiguousarray(t.reshape(-1, H, W).to(device="cpu", dtype=torch.bool).numpy()), lead


def _cut(sil: np.ndarray, K: int, mode: str, min_lines: int, numba: bool, transpose: bool, lead: tuple,
         device) -> Slabs:
    n, se, line = (_cut_numba if numba else _cut_python)(sil, K, mode, min_lines, transpose)
    height = np.where(se[:, 2] >= 0, se[:, 1] - se[:, 0] + 1, -1)
    out = (n, se[:, 0], se[:, 1], se[:, 2], height, line)
    return Slabs(*(torch.from_numpy(np.ascontiguousarray(x)).reshape((*lead, *x.shape[1:])).to(device) for x in out))


def _device(sil) -> torch.device:
    return sil.device if isinstance(sil, Tensor) else torch.device("cpu")


def cut_slabs(sil, K: int, mode: str = "fidelity", min_lines: int = MIN_LINES, backend: str = "auto") -> Slabs:
    """Horizontal slab analysis of bool silhouettes.

    Args:
        sil: ``[*, H, W]`` bool (numpy or torch), True = foreground, ``[row, col]``.
        K: maximum slab count (``K_d = 5`` for the bank, ``K_t = 10`` for test views).
        mode: ``"fidelity"`` (released code, quirks included) or ``"clean"`` (module docstring).
        min_lines: thin-slab post-merge threshold (8 in the released code).
        backend: ``"auto"``, ``"numba"`` or ``"python"`` (module docstring).

    Returns:
        :class:`~bishtorch.structures.Slabs` with leading dims ``[*]``, padded to ``K`` with ``-1``,
        on ``sil``'s device (CPU for numpy input). The cut itself always runs on the CPU.

    Example:
        >>> sil = torch.zeros(64, 64, dtype=torch.bool); sil[10:50, 20:40] = True
        >>> s = cut_slabs(sil, 5); s.n.shape, s.start.shape, s.line.shape
        (torch.Size([]), torch.Size([5]), torch.Size([5, 64]))
    """
    numba = _check(mode, backend)
    arr, lead = _as_numpy(sil, K, min_lines)
    return _cut(arr, K, mode, min_lines, numba, False, lead, _device(sil))


def cut_slabs_hv(sil, K: int, mode: str = "fidelity", min_lines: int = MIN_LINES,
                 backend: str = "auto") -> SlabsHV:
    """Horizontal and vertical analyses of ``sil [*, H, W]``.

    Returns:
        :class:`SlabsHV` ``(h, v)``; ``v`` is :func:`cut_slabs` of the transposed images, so its
        ``start/end/rep`` are columns of the original and ``line[k, j]`` is pixel ``(j, rep)`` (the released
        code stores the vertical lines flipped; no distance or boundary depends on that).
    """
    numba = _check(mode, backend)
    arr, lead = _as_numpy(sil, K, min_lines)
    device = _device(sil)
    return SlabsHV(*(_cut(arr, K, mode, min_lines, numba, tr, lead, device) for tr in (False, True)))
