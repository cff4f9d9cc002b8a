"""Readers for the labelled PSB files: ASCII OFF meshes and ``<id>_labels.txt`` part labels.

Every error names the file and what is wrong (:class:`MeshFormatError`); nothing is returned half-read.
"""

import numpy as np

from bishtorch.errors import FileFormatError


class MeshFormatError(FileFormatError):
    """A mesh or label file is malformed; the message names the file and the problem."""

    def __init__(self, path: str, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path, self.problem = str(path), problem


def parse_off(data: bytes | str, path: str = "<off>") -> tuple[np.ndarray, np.ndarray]:
    """Parse an ASCII OFF triangle mesh.

    Args:
        data: file contents.
        path: name used in error messages.

    Returns:
        ``(vertices [V, 3] float64, faces [F, 3] int64)``.

    Raises:
        MeshFormatError: bad header, truncated vertex or face list, non-triangle faces, indices out of range,
            non-finite coordinates or an empty mesh.
    """
    text = data.decode("ascii", errors="replace") if isinstance(data, bytes) else data
    fast = _parse_off_fast(text)
    if fast is not None:
        return fast
    # Slow path, line by line, for files the fast path rejects: it finds and names the problem.
    # Tokenise ignoring comments; OFF allows the counts on the header line ("OFF 8 12 0").
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0].startswith("OFF"):
        raise MeshFormatError(path, "not an OFF file (first line must start with 'OFF')")
    head = lines[0][3:].split()
    body = lines[1:]
    if not head:
        if not body:
            raise MeshFormatError(path, "truncated: missing the 'nV nF nE' counts line")
        head, body = body[0].split(), body[1:]
    try:
        n_v, n_f = int(head[0]), int(head[1])
    except (ValueError, IndexError):
        raise MeshFormatError(path, f"bad counts line {' '.join(head)!r} (expected 'nV nF nE')") from None
    if n_v <= 0 or n_f <= 0:
        raise MeshFormatError(path, f"empty mesh ({n_v} vertices, {n_f} faces)")
    if n_v + n_f > len(body):  # also a huge count: never allocated
        raise MeshFormatError(
            path, f"truncated: header announces {n_v} vertices + {n_f} faces, file has {len(body)} data lines")
    try:
        vertices = np.array([ln.split()[:3] for ln in body[:n_v]], dtype=np.float64)
    except ValueError:
        raise MeshFormatError(path, "vertex lines must hold 3 numbers each") from None
    if vertices.shape != (n_v, 3):
        raise MeshFormatError(path, "vertex lines must hold 3 numbers each")
    if not np.isfinite(vertices).all():
        bad = int(np.flatnonzero(~np.isfinite(vertices).all(1))[0])
        raise MeshFormatError(path, f"non-finite (NaN/inf) coordinate at vertex {bad}")
    rows = [ln.split() for ln in body[n_v:n_v + n_f]]
    if any(len(r) < 4 or r[0] != "3" for r in rows):
        bad = next(i for i, r in enumerate(rows) if len(r) < 4 or r[0] != "3")
        raise MeshFormatError(path, f"face {bad} is not a triangle ('3 i j k' expected)")
    try:
        faces = np.array([r[1:4] for r in rows], dtype=np.int64)
    except ValueError:
        raise MeshFormatError(path, "face indices must be integers") from None
    if faces.min() < 0 or faces.max() >= n_v:
        bad = int(np.flatnonzero((faces < 0).any(1) | (faces >= n_v).any(1))[0])
        raise MeshFormatError(path, f"face {bad} has a vertex index outside 0..{n_v - 1}")
    return vertices, faces


def _parse_off_fast(text: str) -> tuple[np.ndarray, np.ndarray] | None:
    """Token-based parse of a well-formed triangle OFF; ``None`` when anything looks off."""
    if "#" in text or not text.startswith("OFF"):
        return None
    tok = text[3:].split(None, 3)
    if len(tok) < 4:
        return None
    try:
        n_v, n_f = int(tok[0]), int(tok[1])
        int(tok[2])
    except ValueError:
        return None
    if n_v <= 0 or n_f <= 0 or 3 * n_v + 4 * n_f > len(tok[3]):  # more numbers than characters: truncated
        return None
    rest = tok[3].split(None, 3 * n_v + 4 * n_f)
    if len(rest) < 3 * n_v + 4 * n_f:
        return None
    try:
        vertices = np.array(rest[:3 * n_v], dtype=np.float64).reshape(n_v, 3)
        faces = np.array(rest[3 * n_v:3 * n_v + 4 * n_f], dtype=np.int64).reshape(n_f, 4)
    except ValueError:
        return None
    if (faces[:, 0] != 3).any() or not np.isfinite(vertices).all():
        return None
    faces = faces[:, 1:]
    if faces.min() < 0 or faces.max() >= n_v:
        return None
    return vertices, faces


def parse_face_labels(data: bytes | str, n_faces: int, path: str = "<labels>") -> dict[str, np.ndarray]:
    """Parse a PSB ``<id>_labels.txt``: pairs of lines, a label name then its 1-based face indices.

    Args:
        data: file contents (CRLF or LF).
        n_faces: number of faces of the mesh, to check ranges and coverage.
        path: name used in error messages.

    Returns:
        ``{label name: 0-based face indices}``.

    Raises:
        MeshFormatError: odd number of lines, repeated label, indices not integers or outside ``1..n_faces``,
            a face listed twice, or faces left unlabelled.
    """
    text = data.decode("ascii", errors="replace") if isinstance(data, bytes) else data
    lines = [ln.strip() for ln in text.splitlines()]
    while lines and not lines[-1]:
        lines.pop()
    if len(lines) % 2:
        raise MeshFormatError(path, f"odd number of lines ({len(lines)}): expected name / indices pairs")
    out: dict[str, np.ndarray] = {}
    seen = np.zeros(n_faces, dtype=bool)
    for k in range(0, len(lines), 2):
        name = lines[k]
        if not name:
            raise MeshFormatError(path, f"line {k + 1}: empty label name")
        if name in out:
            raise MeshFormatError(path, f"label {name!r} appears twice")
        try:
            idx = np.array(lines[k + 1].split(), dtype=np.int64)
        except ValueError:
            raise MeshFormatError(path, f"line {k + 2}: face indices of {name!r} must be integers") from None
        if idx.size and (idx.min() < 1 or idx.max() > n_faces):
            raise MeshFormatError(path, f"label {name!r}: face index outside 1..{n_faces}")
        idx = idx - 1
        if seen[idx].any() or np.unique(idx).size != idx.size:
            raise MeshFormatError(path, f"label {name!r}: a face is labelled twice")
        seen[idx] = True
        out[name] = idx
    if not seen.all():
        raise MeshFormatError(path, f"{int((~seen).sum())} of {n_faces} faces are unlabelled")
    return out
