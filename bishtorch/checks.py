"""Checks at the doors of the public API (as kornia's ``KORNIA_CHECK_SHAPE``): shape, dtype, device and finite
values, each failing with an :mod:`bishtorch.errors` error that names the argument, the expected and the found.

Shapes are written as sequences of sizes and names: an ``int`` must match, a name (``"N"``) binds on first use
and must then match everywhere in the same ``dims`` dict, ``"*"`` matches any number of leading axes.

Example:
    >>> import torch
    >>> dims = {}
    >>> check_shape("points", torch.zeros(5, 3), ("N", 3), dims)
    >>> check_shape("labels", torch.zeros(4), ("N",), dims)
    Traceback (most recent call last):
    ...
    bishtorch.errors.InputError: labels: expected shape [N=5], got [4]
"""

import contextvars
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import numpy as np
import torch
from torch import Tensor

from bishtorch.errors import ConfigError, InputError, InputTypeError

__all__ = ["as_tensor", "check_shape", "check_floating", "check_integer", "check_finite", "check_same_device",
           "check_range", "check_setting", "check_choice", "check_at_least", "check_positive", "check_tensor",
           "check_int_arg", "trusted"]


def _fmt(shape: Sequence, dims: dict) -> str:
    return "[" + ", ".join(f"{d}={dims[d]}" if isinstance(d, str) and d in dims and d != "*" else str(d)
                           for d in shape) + "]"


def as_tensor(name: str, x, dtype: torch.dtype | None = None) -> Tensor:
    """``x`` as a tensor: tensors pass through, numpy arrays and nested lists of numbers are converted
    (``dtype`` for the conversion only); anything else is an :class:`InputTypeError`."""
    if isinstance(x, Tensor):
        return x
    if isinstance(x, np.ndarray | list | tuple):
        try:
            arr = np.asarray(x)
        except ValueError as e:  # ragged lists
            raise InputTypeError(f"{name}: expected a tensor or an array of numbers, got a ragged sequence") from e
        if arr.dtype.kind not in "biuf":
            raise InputTypeError(f"{name}: expected numbers, got an array of dtype {arr.dtype}")
        return torch.as_tensor(arr, dtype=dtype)
    raise InputTypeError(f"{name}: expected a torch.Tensor (or numpy array), got {type(x).__name__}")


def check_shape(name: str, x: Tensor, shape: Sequence, dims: dict | None = None) -> None:
    """``x.shape`` against ``shape`` (ints, names bound in ``dims``, a leading ``"*"``)."""
    dims = {} if dims is None else dims
    before = dict(dims)                                  # the message shows the sizes bound by earlier checks
    shape = tuple(shape)
    lead = shape[:1] == ("*",)
    want = shape[1:] if lead else shape
    got = tuple(x.shape)
    if (len(got) < len(want)) if lead else (len(got) != len(want)):
        raise InputError(f"{name}: expected shape {_fmt(shape, before)}, got {list(got)}")
    tail = got[len(got) - len(want):]
    for d, g in zip(want, tail, strict=True):
        if isinstance(d, int):
            if d != g:
                raise InputError(f"{name}: expected shape {_fmt(shape, before)}, got {list(got)}")
        elif d in dims and dims[d] != g:
            raise InputError(f"{name}: expected shape {_fmt(shape, before)}, got {list(got)}")
        else:
            dims.setdefault(d, g)


def check_floating(name: str, x: Tensor) -> None:
    if not x.is_floating_point():
        raise InputTypeError(f"{name}: expected a floating-point tensor, got dtype {x.dtype}")


def check_integer(name: str, x: Tensor) -> None:
    if x.is_floating_point() or x.is_complex() or x.dtype == torch.bool:
        raise InputTypeError(f"{name}: expected an integer tensor, got dtype {x.dtype}")


def check_finite(name: str, x: Tensor) -> None:
    if x.numel() and not bool(torch.isfinite(x).all()):
        bad = int((~torch.isfinite(x)).sum())
        raise InputError(f"{name}: {bad} of {x.numel()} values are NaN or infinite")


def check_range(name: str, x: Tensor, low=None, high=None) -> None:
    """``low <= x <= high`` elementwise (either bound optional)."""
    if not x.numel():
        return
    lo, hi = x.min().item(), x.max().item()
    if (low is not None and lo < low) or (high is not None and hi > high):
        rng = f"[{'-inf' if low is None else low}, {'inf' if high is None else high}]"
        raise InputError(f"{name}: values must lie in {rng}, found [{lo}, {hi}]")


def check_same_device(names_and_tensors: dict[str, Tensor]) -> None:
    devices = {n: t.device for n, t in names_and_tensors.items()}
    if len(set(devices.values())) > 1:
        found = ", ".join(f"{n} on {d}" for n, d in devices.items())
        raise InputError(f"tensors must be on one device, found {found}")


def check_setting(key: str, value, ok: bool, expected: str) -> None:
    """A settings dataclass's field ``key`` (in its ``__post_init__``): :class:`ConfigError` naming the key, the
    expected and the found unless ``ok``. :func:`bishtorch.config.convert.build` prefixes the key path."""
    if not ok:
        detail = f"expected {expected}, got {value!r}"
        raise ConfigError(f"{key}: {detail}", key=key, detail=detail)


def check_choice(key: str, value, choices: Sequence) -> None:
    """``value`` one of ``choices`` (:func:`check_setting`)."""
    check_setting(key, value, value in tuple(choices), f"one of {list(choices)}")


def check_at_least(cfg, low, *keys: str) -> None:
    """Each field ``keys`` of ``cfg`` an integer (``low`` an int) or number >= ``low``; ``None`` allowed."""
    for k in keys:
        v = getattr(cfg, k)
        if v is not None:
            ok = isinstance(v, int | float) and not isinstance(v, bool) and v >= low
            check_setting(k, v, ok, f"a number >= {low}")


def check_positive(cfg, *keys: str) -> None:
    """Each field ``keys`` of ``cfg`` a number > 0 (``None`` allowed)."""
    for k in keys:
        v = getattr(cfg, k)
        if v is not None:
            check_setting(k, v, isinstance(v, int | float) and not isinstance(v, bool) and v > 0, "a number > 0")


_KINDS = {"float": check_floating, "int": check_integer}
_TRUSTED = contextvars.ContextVar("bishtorch_checks_trusted", default=False)


@contextmanager
def trusted() -> Iterator[None]:
    """Inside the block :func:`check_tensor` skips its value scans (finite values, ranges) and checks shapes and
    dtypes only: for the pipeline's own calls of a kernel on data it produced from inputs validated at its door.
    Measured on this project's 2-core CPU (busy): a finite or range scan of the ``[40, 256, 256]`` per-cloud
    images costs 10-50 ms against about 190 ms of segmenting the cloud; a shape / dtype check is ~microseconds."""
    token = _TRUSTED.set(True)
    try:
        yield
    finally:
        _TRUSTED.reset(token)


def check_tensor(name: str, x, shape: Sequence | None = None, kind: str | None = None, finite: bool = False,
                 dims: dict | None = None, low=None, high=None) -> Tensor:
    """The one-line door of an ``ops`` / ``pipeline`` argument: ``x`` as a tensor (:func:`as_tensor`), its shape
    (:func:`check_shape`, names bound in ``dims``), ``kind`` ``"float"`` / ``"int"`` / ``"bool"`` (integers 0 / 1
    pass as bool) / ``None``, finite values and the range ``[low, high]``; returns the tensor."""
    x = as_tensor(name, x)
    if shape is not None:
        check_shape(name, x, shape, dims)
    scan = not _TRUSTED.get()
    if kind == "bool":
        if x.dtype != torch.bool:
            check_integer(name, x)
            if scan:
                check_range(name, x, 0, 1)
    elif kind is not None:
        _KINDS[kind](name, x)
    if finite and scan:
        check_finite(name, x)
    if (low is not None or high is not None) and scan:
        check_range(name, x, low, high)
    return x


def check_int_arg(name: str, value, low: int | None = None) -> int:
    """A Python integer argument (``bool`` excluded, a 0-d integer tensor accepted) ``>= low``."""
    if isinstance(value, Tensor) and value.dim() == 0 and not value.is_floating_point():
        value = int(value)
    if not isinstance(value, int | np.integer) or isinstance(value, bool):
        raise InputTypeError(f"{name}: expected an integer, got {type(value).__name__} {value!r}")
    if low is not None and value < low:
        raise InputError(f"{name}: expected an integer >= {low}, got {value}")
    return int(value)
