"""Plain mappings (composed by Hydra at the entry points) -> typed settings dataclasses.

The library below the entry points only sees dataclasses. :func:`build` checks every key and value against the
dataclass fields (unknown keys, wrong types and values outside a ``Literal`` are errors that name the full key
path), so a typo in a YAML file fails before anything runs.
"""

import dataclasses
import types
import typing
from typing import Any, Literal, get_args, get_origin

from bishtorch.errors import ConfigError

__all__ = ["ConfigError", "build", "to_dict"]


def _is_optional(tp) -> tuple[bool, Any]:
    if get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) != len(get_args(tp)):
            return True, args[0] if len(args) == 1 else typing.Union[tuple(args)]  # noqa: UP007
    return False, tp


def _convert(tp, value, path: str):
    optional, inner = _is_optional(tp)
    if value is None:
        if optional or tp is Any:
            return None
        raise ConfigError(f"{path}: must not be null")
    tp = inner
    origin = get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp):
        if dataclasses.is_dataclass(value) and isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping for {tp.__name__}, got {type(value).__name__}")
        return build(tp, value, path)
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{path}: {value!r} is not one of {list(get_args(tp))}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__}")
        args = get_args(tp)
        item_tp = args[0] if args else Any
        out = [_convert(item_tp, v, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {type(value).__name__}")
        return dict(value)
    if origin in (typing.Union, types.UnionType):
        for alt in get_args(tp):
            try:
                return _convert(alt, value, path)
            except ConfigError:
                pass
        raise ConfigError(f"{path}: {value!r} matches none of {get_args(tp)}")
    if tp is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if tp in (int, str, bool) and type(value) is tp:
        return value
    if tp is int and isinstance(value, float) and value.is_integer():
        return int(value)
    raise ConfigError(f"{path}: expected {getattr(tp, '__name__', tp)}, got {value!r}")


def build(cls, mapping: dict | None, path: str = ""):
    """Build dataclass ``cls`` from ``mapping``; missing keys take the field defaults.

    Raises:
        ConfigError: unknown key, wrong type or value; the message names the key path (``demo.data.seed``).
    """
    mapping = dict(mapping or {})
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        where = f"{path}: " if path else ""
        raise ConfigError(f"{where}unknown key(s) {unknown} for {cls.__name__}; known: {sorted(fields)}")
    kwargs = {}
    for name, value in mapping.items():
        kwargs[name] = _convert(hints[name], value, f"{path}.{name}" if path else name)
    try:
        return cls(**kwargs)
    except ConfigError as e:  # a range check of the dataclass: prefix the key path
        if e.key is None or not path:
            raise
        raise ConfigError(f"{path}.{e.key}: {e.detail}", f"{path}.{e.key}", e.detail) from None
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{path or cls.__name__}: {e}") from None


def to_dict(obj) -> dict:
    """Dataclass -> plain dict (for writing resolved settings next to results)."""
    return dataclasses.asdict(obj)
