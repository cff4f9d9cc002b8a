"""Device selection at the entry points (library code takes the device of its inputs)."""

import re

import torch

from bishtorch.checks import check_setting
from bishtorch.threads import set_cpu_threads  # noqa: F401  (re-export: the thread policy lives there)

DEVICE_NAMES = "cpu, cuda, cuda:N or auto"


def check_device_name(name: str, key: str = "device") -> None:
    """``name`` one of :data:`DEVICE_NAMES` (a :class:`~bishtorch.errors.ConfigError` naming ``key`` otherwise)."""
    ok = isinstance(name, str) and re.fullmatch(r"cpu|auto|cuda(:\d+)?", name) is not None
    check_setting(key, name, ok, DEVICE_NAMES)


def resolve_device(name: str) -> torch.device:
    """``"auto"`` -> CUDA when available, else CPU; ``"cuda"`` without CUDA is an error, not a silent fallback."""
    check_device_name(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        check_setting("device", name, False, "a device of this machine: CUDA is not available (use cpu or auto)")
    return dev


def synchronize(device: torch.device | str | None) -> None:
    """Wait for queued CUDA work on ``device`` (no-op on CPU), so that wall-clock timings are honest."""
    if device is not None and torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)
