"""Choice between the torch code of an op (any device) and its numba CPU kernel."""

import importlib.util

import numpy as np
import torch
from torch import Tensor

BACKENDS = ("auto", "torch", "numba")
HAVE_NUMBA = importlib.util.find_spec("numba") is not None


def use_numba(backend: str, device: torch.device) -> bool:
    """Whether ``backend`` runs the numba kernel: ``"numba"``, or ``"auto"`` for CPU tensors when numba is installed."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r} (expected one of {BACKENDS})")
    return backend == "numba" or (backend == "auto" and device.type == "cpu" and HAVE_NUMBA)


def to_numpy(t: Tensor) -> np.ndarray:
    """Contiguous CPU array of ``t`` (no copy for a contiguous CPU tensor)."""
    return t.detach().cpu().contiguous().numpy()
