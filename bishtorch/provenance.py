"""Where a result came from: commit, package versions, device; atomic files, and sealed ones.

Every result file the project writes (benchmarks, experiment runs, reports) carries :func:`metadata`. Saved data
that is read back (banks, run folders' fold files) is *sealed*: it carries its schema version and the sha256 of
its payload, checked when read (:func:`write_sealed` / :func:`read_sealed` for binary files, ``seal=`` of
:func:`write_json` / :func:`read_json` for JSON), so that a torn or altered file is a named
:class:`~bishtorch.errors.ChecksumError`, never data that differs from what was written.
"""

import hashlib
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

from bishtorch.errors import ChecksumError, FileFormatError
from bishtorch.paths import REPO_ROOT

SEAL_MAGIC = b"BISHTORCH-SEALED\n"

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


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def write_sealed(path: str | Path, payload: bytes, kind: str, schema: int) -> Path:
    """Write ``payload`` atomically behind a one-line JSON header (``kind``, ``schema``, size, sha256)."""
    head = json.dumps({"kind": kind, "schema": schema, "size": len(payload), "sha256": _sha256(payload)})
    return write_bytes(path, SEAL_MAGIC + head.encode() + b"\n" + payload)


def read_sealed(path: str | Path, kind: str, schema: int, error: type[ChecksumError] = ChecksumError) -> bytes | None:
    """The payload of a file of :func:`write_sealed`, checked against its header; ``None`` for a file written
    before files were sealed (no header: the caller reads it the old way).

    Raises:
        ChecksumError (or ``error``): another kind or schema version, a damaged header, a payload of another
            size or checksum; the message names the file and says to rebuild it.
    """
    path = Path(path)
    data = path.read_bytes()
    if not data.startswith(SEAL_MAGIC):
        return None
    line, _, payload = data[len(SEAL_MAGIC):].partition(b"\n")
    try:
        head = json.loads(line)
        found = (head["kind"], head["schema"], head["size"], head["sha256"])
    except (ValueError, KeyError, TypeError):
        raise error(f"{path}: damaged header of a sealed {kind} file: delete it to rebuild") from None
    if found[0] != kind or found[1] != schema:
        raise error(f"{path}: a {found[0]} file of schema {found[1]}, expected a {kind} of schema {schema}: "
                    "rebuild it")
    if found[2] != len(payload) or found[3] != _sha256(payload):
        raise error(f"{path}: the {kind}'s payload ({len(payload)} bytes) does not match its checksum "
                    f"({found[2]} bytes written): a torn or altered file, delete it to rebuild")
    return payload


SEAL_KEY = "_seal"


def _json_digest(obj) -> str:
    return _sha256(json.dumps(obj, sort_keys=True, allow_nan=True).encode())


def write_json(path: str | Path, obj, indent: int | None = 1, seal: int | None = None) -> Path:
    """Write ``obj`` as JSON atomically; ``seal``: a schema version, written with the sha256 of ``obj`` under
    ``"_seal"`` (``obj`` a dict), which :func:`read_json` checks."""
    if seal is not None:
        digest = _json_digest(json.loads(json.dumps(obj, allow_nan=True)))   # as it will be read back
        obj = {**obj, SEAL_KEY: {"schema": seal, "sha256": digest}}
    return write_bytes(path, json.dumps(obj, indent=indent, allow_nan=True).encode())


def read_json(path: str | Path, seal: int | None = None):
    """Read a JSON file; errors name the file (:class:`~bishtorch.errors.FileFormatError`). A sealed file
    (:func:`write_json` with ``seal``) is checked and returned without its seal; ``seal``: the schema version
    it must have (an unsealed file then passes, as written before files were sealed).

    Raises:
        FileFormatError: not valid JSON (a torn file, for instance).
        ChecksumError: a seal that does not match the content, or of another schema version.
    """
    path = Path(path)
    try:
        obj = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise FileFormatError(f"{path}: not valid JSON ({e})") from None
    if not (isinstance(obj, dict) and SEAL_KEY in obj):
        return obj
    s = obj.pop(SEAL_KEY)
    if not isinstance(s, dict) or s.get("sha256") != _json_digest(obj):
        raise ChecksumError(f"{path}: the content does not match its checksum (a torn or altered file)")
    if seal is not None and s.get("schema") != seal:
        raise ChecksumError(f"{path}: schema {s.get('schema')}, this version reads schema {seal}")
    return obj
