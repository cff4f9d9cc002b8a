"""Process memory policy: keep freed heap memory for reuse (glibc), applied by the ``bishtorch`` CLI.

A segmenter call allocates and frees tens of MB of temporaries per cloud (the ``[V, H, W]`` index, label, penalty
and weight maps of 40 views of 256 x 256). glibc serves blocks above its mmap threshold with fresh pages and hands
the free top of the heap back to the kernel above its trim threshold, so every cloud page-faults and zeroes those
pages again: 15-30 ms of a 0.15 s cloud on the benchmark's 2-core CPU (``bishtorch bench segmenter``).
:func:`retain_freed_memory` fixes the mmap threshold at glibc's maximum (32 MiB) and turns trimming off, so freed
blocks are reused. Results do not depend on it; the price is a process that keeps its peak heap.
``$BISHTORCH_MALLOC=default`` leaves glibc's policy alone.
"""

import ctypes
import os
import sys

__all__ = ["ENV_VAR", "applied", "retain_freed_memory"]

ENV_VAR = "BISHTORCH_MALLOC"
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3     # glibc's mallopt parameters
_MMAP_THRESHOLD_MAX = 32 << 20                    # its cap on 64-bit systems
_applied = False


def retain_freed_memory() -> bool:
    """Raise glibc's mmap threshold to its maximum and disable heap trimming for this process; returns whether
    it was applied (not on other C libraries or platforms, nor with ``$BISHTORCH_MALLOC=default``)."""
    if os.environ.get(ENV_VAR, "").strip().lower() == "default" or not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    global _applied
    _applied = bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)) and bool(mallopt(_M_TRIM_THRESHOLD, -1))
    return _applied


def applied() -> bool:
    """Whether :func:`retain_freed_memory` is in force (for benchmark metadata)."""
    return _applied
