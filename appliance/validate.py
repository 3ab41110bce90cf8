"""Turning TOML tables into frozen dataclasses, once, with errors that name the key path.

Field types understood: bool, int, float (ints accepted), str, ``Literal[...]``, tuples of
these (``tuple[float, ...]`` or fixed length), and ``X | None``. Field metadata may carry
``min``/``max`` (inclusive bounds) and ``help`` (said in errors).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal


def describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(describe(a) for a in typing.get_args(tp))
    if origin is tuple:
        args = typing.get_args(tp)
        inner = describe(args[0]) if args else "value"
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {inner}"
        return f"a list of {len(args)} {inner}"
    if tp is type(None):
        return "nothing"
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def coerce(value: Any, tp: Any, path: str) -> Any:
    """Return ``value`` as type ``tp`` or raise ValueError naming ``path``."""
    origin = typing.get_origin(tp)
    bad = ValueError(f"{path}: {value!r} is not {describe(tp)}")
    if origin is Literal:
        if value in typing.get_args(tp):
            return value
        raise bad
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(tp):
            if option is type(None):
                continue
            try:
                return coerce(value, option, path)
            except ValueError:
                pass
        raise bad
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise bad
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ValueError(f"{path}: expected {len(args)} values, got {len(value)}")
        return tuple(coerce(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=False)))
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise bad
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise bad
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ValueError(f"{path}: {value!r} is not a finite number")
            return float(value)
        raise bad
    if tp is str:
        if isinstance(value, str):
            return value
        raise bad
    raise TypeError(f"{path}: unsupported field type {tp!r}")


def check_bounds(value: Any, meta: Mapping[str, Any], path: str) -> None:
    if value is None:
        return
    items = value if isinstance(value, tuple) else (value,)
    for item in items:
        if not isinstance(item, int | float) or isinstance(item, bool):
            continue
        if "min" in meta and item < meta["min"]:
            raise ValueError(f"{path}: {item!r} is below the minimum {meta['min']}")
        if "max" in meta and item > meta["max"]:
            raise ValueError(f"{path}: {item!r} is above the maximum {meta['max']}")


def build(cls: type, table: Mapping[str, Any], path: str, problems: list[str]) -> Any:
    """Build dataclass ``cls`` from ``table``; append problems (and return None) on error."""
    if not isinstance(table, Mapping):
        problems.append(f"{path}: expected a table, got {table!r}")
        return None
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    start = len(problems)
    for key in table:
        if key not in fields:
            allowed = ", ".join(sorted(fields)) or "no keys"
            problems.append(f"{path}.{key}: unknown key; allowed: {allowed}")
    values: dict[str, Any] = {}
    for name, spec in fields.items():
        key_path = f"{path}.{name}" if path else name
        if name not in table:
            if spec.default is dataclasses.MISSING and spec.default_factory is dataclasses.MISSING:
                problems.append(f"{key_path}: required ({describe(hints[name])})")
            continue
        try:
            value = coerce(table[name], hints[name], key_path)
            check_bounds(value, spec.metadata, key_path)
            values[name] = value
        except ValueError as exc:
            help_text = spec.metadata.get("help")
            problems.append(f"{exc}" + (f" ({help_text})" if help_text else ""))
    if len(problems) > start:
        return None
    try:
        return cls(**values)
    except (ValueError, TypeError) as exc:
        problems.append(f"{path}: {exc}")
        return None


def bounded(default: Any, *, low: float | None = None, high: float | None = None,
            help: str = "") -> Any:
    """A dataclass field with bounds and a help text for error messages."""
    meta: dict[str, Any] = {"help": help}
    if low is not None:
        meta["min"] = low
    if high is not None:
        meta["max"] = high
    return dataclasses.field(default=default, metadata=meta)
