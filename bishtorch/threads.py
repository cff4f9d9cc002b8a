"""CPU thread policy: the one place that sets torch's and numba's thread counts.

On a machine shared with other jobs (more runnable threads than cores), torch's intra-op thread pool is
slower with 2 threads than with 1: its OpenMP workers wait for each other at every parallel region while the
scheduler runs someone else, and a region lasts microseconds (the BiSH kernels are many small tensor ops).
``bishtorch/benchmarks/bm_threads.py`` (``bishtorch bench threads``) measures the matching and the segmenter with
1 and 2 threads, quiet and under a background load, with OpenMP's default wait policy and with
``OMP_WAIT_POLICY=PASSIVE`` / ``KMP_BLOCKTIME=0`` (see the README's speed section for the table).

Policy (:func:`apply_thread_policy`): ``$BISHTORCH_THREADS`` when set, else :data:`DEFAULT_THREADS` (1, the
count that is never slower than one thread whatever the load). More threads are an explicit choice
(``set_cpu_threads(n)``, ``threads=`` of the CLIs) for a machine known to be quiet.

The OpenMP wait policy can only be chosen before the OpenMP runtime starts (in practice: before ``import
torch``): :func:`prefer_passive_wait` sets it for this process if that is still possible (the ``bishtorch``
CLI calls it first), :func:`passive_wait_env` gives the environment for a child process.

Huge pages: torch's CPU allocator takes every large tensor from fresh ``mmap`` pages, and on this kind of
machine the page faults cost more than the arithmetic (measured: allocating and filling a 512 MB tensor takes
249 ms, 25 ms to fill it again; numpy, which asks for transparent huge pages, 61 ms). ``THP_MEM_ALLOC_ENABLE=1``
makes torch ask for them too (57 ms); it is read when torch first allocates, so :func:`prefer_passive_wait`
sets it with the wait policy (it changes speed only; a value already set is kept).

Freed memory is the other process-wide setting that changes speed: :mod:`bishtorch.memory`.
"""

import os
import sys

from bishtorch import memory

__all__ = ["DEFAULT_THREADS", "ENV_VAR", "HUGE_PAGES", "apply_thread_policy", "default_cpu_threads", "passive_wait_env",
           "prefer_passive_wait", "set_cpu_threads", "thread_state"]

DEFAULT_THREADS = 1
"""Threads when nothing is asked for: never slower than one thread (``bm_threads``)."""
ENV_VAR = "BISHTORCH_THREADS"
PASSIVE_WAIT = {"OMP_WAIT_POLICY": "PASSIVE", "KMP_BLOCKTIME": "0"}
"""OpenMP settings that make idle workers sleep instead of spinning (libgomp / Intel OpenMP)."""
HUGE_PAGES = {"THP_MEM_ALLOC_ENABLE": "1"}
"""torch's CPU allocator: large tensors on transparent huge pages (``madvise``), far fewer page faults."""


def set_cpu_threads(n: int) -> None:
    """Use ``n`` CPU threads in torch and in the numba kernels (capped at numba's configured maximum). The
    numba renderer shares its views out to ``torch.get_num_threads()`` Python threads, so it follows too."""
    import torch

    n = max(1, int(n))
    try:
        import numba
    except ImportError:
        pass
    else:  # first: launching numba's threading layer (OpenMP) resets OpenMP's thread count, which torch reads
        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(n)


def default_cpu_threads() -> int:
    """``$BISHTORCH_THREADS`` if set (a positive integer), else :data:`DEFAULT_THREADS`."""
    raw = os.environ.get(ENV_VAR, "").strip()
    if not raw:
        return DEFAULT_THREADS
    try:
        n = int(raw)
    except ValueError:
        raise ValueError(f"${ENV_VAR} must be a positive integer, got {raw!r}") from None
    if n < 1:
        raise ValueError(f"${ENV_VAR} must be a positive integer, got {raw!r}")
    return n


def apply_thread_policy(n: int | None = None) -> int:
    """Set the CPU threads to ``n``, or to :func:`default_cpu_threads` when ``n`` is None; returns the count."""
    n = default_cpu_threads() if n is None else int(n)
    set_cpu_threads(n)
    return n


def prefer_passive_wait() -> bool:
    """Set :data:`PASSIVE_WAIT` and :data:`HUGE_PAGES` in this process's environment (keeping values already
    set) if torch is not imported yet; returns whether it could."""
    if "torch" in sys.modules:
        return False
    for k, v in {**PASSIVE_WAIT, **HUGE_PAGES}.items():
        os.environ.setdefault(k, v)
    return True


def passive_wait_env(env: dict | None = None) -> dict:
    """A copy of ``env`` (default ``os.environ``) with :data:`PASSIVE_WAIT` set, for a child process."""
    out = dict(os.environ if env is None else env)
    out.update(PASSIVE_WAIT)
    return out


def thread_state() -> dict:
    """The current settings, for benchmark metadata."""
    import torch

    state = {"torch_threads": torch.get_num_threads(), "torch_interop_threads": torch.get_num_interop_threads(),
             **{k: os.environ.get(k) for k in (*PASSIVE_WAIT, *HUGE_PAGES, "OMP_NUM_THREADS", ENV_VAR)},
             "retain_freed_memory": memory.applied()}
    try:
        import numba

        state["numba_threads"] = numba.get_num_threads()
    except ImportError:
        pass
    return state
