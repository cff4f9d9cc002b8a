"""The PLY header, read strictly: what the point-cloud readers check before they trust a file's body.

A header that is not PLY, a misspelt or unknown property type, a count that is not a non-negative integer, and a
body that does not hold exactly what the header announces (a binary file cut short or with bytes to spare, an
ASCII file with too few rows or a row of text that is no number) are :class:`PlyFormatError` naming the file, so
that no reader returns invented or partial points.
"""

from pathlib import Path
from typing import NamedTuple

import numpy as np

from bishtorch.errors import FileFormatError

__all__ = ["PlyFormatError", "PlyElement", "PlyHeader", "read_ply_header", "check_ply_body"]

TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2", "ushort": "u2",
         "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4", "float": "f4",
         "float32": "f4", "double": "f8", "float64": "f8"}
FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
END = b"end_header"


class PlyFormatError(FileFormatError):
    """A PLY file that cannot be read faithfully; the message names the file and what is wrong."""


class PlyElement(NamedTuple):
    name: str
    count: int
    properties: list[tuple[str, str]]     # (PLY type, name); a list property's type is "list <count> <item>"

    def dtype(self, order: str) -> np.dtype | None:
        """The numpy record type of one row (``None`` with list properties: rows of varying size)."""
        if any(t.startswith("list ") for t, _ in self.properties):
            return None
        return np.dtype([(n, order + TYPES[t]) for t, n in self.properties])


class PlyHeader(NamedTuple):
    format: str                           # ascii, binary_little_endian or binary_big_endian
    elements: list[PlyElement]
    comments: list[str]
    offset: int                           # first byte of the body


def _fail(path, msg: str):
    raise PlyFormatError(f"{path}: {msg}")


def read_ply_header(data: bytes, path: str | Path = "<bytes>") -> PlyHeader:
    """Parse and check the header of the PLY file ``data`` (its bytes)."""
    end = data.find(END)
    if not data.startswith(b"ply") or end < 0:
        _fail(path, "not a PLY file (no 'ply' magic or no end_header)")
    nl = data.find(b"\n", end)
    offset = len(data) if nl < 0 else nl + 1
    try:
        lines = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        _fail(path, "the PLY header is not ASCII text")
    fmt, elements, comments = None, [], []
    for i, line in enumerate(lines[1:], 2):
        words = line.split()
        if not words or words[0] in ("obj_info",):
            continue
        if words[0] == "comment":
            comments.append(line.partition("comment")[2].strip())
        elif words[0] == "format":
            if len(words) != 3 or words[1] not in FORMATS:
                _fail(path, f"header line {i}: unknown format {line!r} (expected one of {list(FORMATS)})")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                _fail(path, f"header line {i}: expected 'element NAME COUNT' with a count >= 0, got {line!r}")
            elements.append(PlyElement(words[1], int(words[2]), []))
        elif words[0] == "property":
            if not elements:
                _fail(path, f"header line {i}: a property before any element")
            if len(words) == 5 and words[1] == "list" and words[2] in TYPES and words[3] in TYPES:
                elements[-1].properties.append((" ".join(words[1:4]), words[4]))
            elif len(words) == 3 and words[1] in TYPES:
                elements[-1].properties.append((words[1], words[2]))
            else:
                _fail(path, f"header line {i}: unknown property type in {line!r} (types: {sorted(set(TYPES))})")
        else:
            _fail(path, f"header line {i}: unknown keyword {words[0]!r}")
    if fmt is None:
        _fail(path, "the header has no format line")
    return PlyHeader(fmt, elements, comments, offset)


def check_ply_body(data: bytes, head: PlyHeader, path: str | Path = "<bytes>") -> None:
    """The body holds exactly what the header announces (binary: the byte count of fixed-size elements, and at
    least as many bytes when rows vary; ASCII: the row count, every value a number)."""
    body = data[head.offset:]
    if head.format == "ascii":
        rows = body.split(b"\n")
        want = sum(e.count for e in head.elements)
        rows = [r for r in rows if r.strip()]
        if len(rows) != want:
            _fail(path, f"the header announces {want} rows, the body has {len(rows)}")
        try:
            values = np.array(b" ".join(rows).split(), dtype=np.float64)
        except ValueError:
            _fail(path, "the body holds values that are not numbers")
        if not np.isfinite(values).all():
            _fail(path, f"the body holds {int((~np.isfinite(values)).sum())} NaN or infinite values")
        return
    order = FORMATS[head.format]
    sizes = [e.dtype(order) for e in head.elements]
    fixed = all(d is not None for d in sizes)
    need = sum(d.itemsize * e.count for d, e in zip(sizes, head.elements, strict=True) if d is not None)
    if len(body) < need or (fixed and len(body) != need):
        _fail(path, f"the header announces {need} bytes of {'data' if fixed else 'fixed-size data at least'}, the "
              f"body has {len(body)} (a file cut short or with bytes to spare)")
