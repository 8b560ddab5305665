"""Generic, strict loading of frozen config dataclasses from TOML tables.

Every key is checked: an unknown key, a wrong type or a non-finite number is a ConfigError that
names the file and the dotted key (``rtctl.toml: control.kp: expected a number (got 'big')``),
never a silent default.  Ranges and rules across keys are the sections' own (``check()``), checked
over the whole tree once it is built (rtctl/configcheck.py, ``validated``), in the same form.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Literal, TypeVar, get_args, get_origin

from rtctl.errors import ConfigError

T = TypeVar("T")


def _fail(where: str, key: str, msg: str, value: object) -> ConfigError:
    return ConfigError(f"{where}: {key}: {msg} (got {value!r})")


def _convert(tp: Any, value: object, key: str, where: str) -> object:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, value, key, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise _fail(where, key, f"expected {tp}", value)
    if origin is Literal:
        if value not in get_args(tp):
            raise _fail(where, key, f"must be one of {list(get_args(tp))}", value)
        return value
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list | tuple):
            raise _fail(where, key, "expected a list", value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{key}[{i}]", where) for i, v in enumerate(value))
        if len(args) != len(value):
            raise _fail(where, key, f"expected a list of {len(args)} values", value)
        return tuple(_convert(a, v, f"{key}[{i}]", where) for i, (a, v) in enumerate(zip(args, value)))
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, dict):
            raise _fail(where, key, "expected a table", value)
        return from_mapping(tp, value, where=where, prefix=key)
    if tp is bool:
        if not isinstance(value, bool):
            raise _fail(where, key, "expected true or false", value)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(where, key, "expected an integer", value)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _fail(where, key, "expected a number", value)
        if not math.isfinite(float(value)):
            raise _fail(where, key, "must be finite", value)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise _fail(where, key, "expected a string", value)
        return value
    raise _fail(where, key, f"unsupported config type {tp}", value)


def from_mapping(cls: type[T], data: dict[str, object], *, where: str, prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; missing keys take the field default."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, object] = {}
    for name, value in data.items():
        key = f"{prefix}.{name}" if prefix else name
        if name not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(f"{where}: {key}: unknown key (known keys here: {known})")
        kwargs[name] = _convert(hints[name], value, key, where)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {prefix or '<top>'}: {exc}") from exc
