"""Where a result came from: commit, package versions, device; and atomic JSON files.

Every result file the project writes (benchmarks, experiment runs, reports) carries :func:`metadata`.
"""

import json
import os
import platform
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import metadata as _pkg
from pathlib import Path

import torch

from bishtorch.paths import REPO_ROOT

_PACKAGES = ("numpy", "scipy", "open3d", "opencv-python-headless", "scikit-learn", "hydra-core", "PyMaxflow")


def git_commit() -> tuple[str, bool | None]:
    """``(commit, dirty_worktree)`` of the repository (``("unknown", None)`` outside a git checkout)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT,
                                    capture_output=True, text=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        return "unknown", None
    return commit, dirty


def versions() -> dict[str, str]:
    """Versions of Python, torch and the main dependencies."""
    out = {"python": platform.python_version(), "torch": torch.__version__}
    for name in _PACKAGES:
        try:
            out[name] = _pkg.version(name)
        except _pkg.PackageNotFoundError:
            pass
    return out


def device_name(device: torch.device | str = "cpu") -> str:
    """Human-readable device, e.g. ``"cpu (x86_64, 2 cores, 2 torch threads)"`` or the GPU's name."""
    device = torch.device(device)
    if device.type == "cuda":
        return f"cuda ({torch.cuda.get_device_name(device)})"
    return f"cpu ({platform.machine()}, {os.cpu_count()} cores, {torch.get_num_threads()} torch threads)"


def metadata(device: torch.device | str = "cpu") -> dict:
    """Commit, versions, platform, device and UTC time, for the head of a result file."""
    device = torch.device(device)
    commit, dirty = git_commit()
    meta = {
        "commit": commit,
        "dirty_worktree": dirty,
        **versions(),
        "platform": platform.platform(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "device": str(device),
        "device_name": device_name(device),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "load_avg": [round(x, 2) for x in os.getloadavg()],  # 1, 5, 15 min, when written: how busy the machine was
    }
    if device.type == "cuda":
        meta["cuda"] = torch.version.cuda
        meta["gpu"] = torch.cuda.get_device_name(device)
    return meta


@contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """The one atomic write: yields a temporary path in ``path``'s folder (created), renamed onto ``path`` when the
    block ends, removed when it raises. ``suffix``: the temporary file's ending (a writer that picks the format
    from it needs ``path``'s own suffix)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` atomically (:func:`atomic_path`: a temporary file in the same folder, then a rename); creates
    the folder."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_json(path: str | Path, obj, indent: int | None = 1) -> Path:
    """Write ``obj`` as JSON atomically."""
    return write_bytes(path, json.dumps(obj, indent=indent, allow_nan=True).encode())


def read_json(path: str | Path):
    """Read a JSON file; errors name the file."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
