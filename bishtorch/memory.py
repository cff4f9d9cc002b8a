"""Process memory policy: keep freed heap memory for reuse (glibc), applied by the ``bishtorch`` CLI.

glibc serves every block above its mmap threshold with fresh pages and hands the free top of the heap back to the
kernel above its trim threshold, so work that allocates and frees the same temporaries over and over touches fresh
memory each time, and fresh memory is what is slow on this kind of virtual machine:

- a segmenter call allocates and frees tens of MB of temporaries per cloud (the ``[V, H, W]`` index, label,
  penalty and weight maps of 40 views of 256 x 256): 15-30 ms of a 0.15 s cloud on the benchmark's 2-core CPU
  (``bishtorch bench segmenter``);
- a PointNet training step at batch 32 x 2,048 points allocates and frees gigabytes, in blocks of up to 512 MB:
  inside a segmentation step the first write of a 512 MB activation took 1.4 s, a second write of the same array
  0.09 s.

:func:`retain_freed_memory` fixes the mmap threshold at glibc's maximum (32 MiB) and turns trimming off, so freed
blocks are reused; with ``all_blocks=True`` (``bishtorch train`` and the PointNet benchmark's workers) no block is
served by ``mmap`` at all, so the large ones are reused too. Results do not depend on it; the price is a process
that keeps its peak heap, plus fragmentation with ``all_blocks`` (a PointNet segmentation step: peak 3.7 GB
without, 5.1 GB with, stable over steps). ``$BISHTORCH_MALLOC=default`` leaves glibc's policy alone.
"""

import ctypes
import os
import sys

__all__ = ["ENV_VAR", "applied", "retain_freed_memory"]

ENV_VAR = "BISHTORCH_MALLOC"
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD, _M_MMAP_MAX = -1, -3, -4  # glibc's mallopt parameters
_MMAP_THRESHOLD_MAX = 32 << 20                                  # its cap on 64-bit systems
_applied = {"mode": None}


def retain_freed_memory(all_blocks: bool = False) -> bool:
    """Raise glibc's mmap threshold to its maximum (``all_blocks``: serve no block by ``mmap``) and disable heap
    trimming for this process; returns whether it was applied (not on other C libraries or platforms, nor with
    ``$BISHTORCH_MALLOC=default``)."""
    if os.environ.get(ENV_VAR, "").strip().lower() == "default" or not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    ok = bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)) and bool(mallopt(_M_TRIM_THRESHOLD, -1))
    if ok and all_blocks:
        ok = bool(mallopt(_M_MMAP_MAX, 0))
    if ok:
        _applied["mode"] = "all_blocks" if all_blocks or _applied["mode"] == "all_blocks" else "up_to_32MiB"
    return ok


def applied() -> str | None:
    """The policy in force (``"up_to_32MiB"``, ``"all_blocks"``), or ``None`` (for benchmark metadata)."""
    return _applied["mode"]
