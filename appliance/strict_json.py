"""Strict JSON text for every machine-readable output: a value that is missing or not finite
(NaN, infinity) is written as ``null``, never as the ``NaN``/``Infinity`` that Python's json
module writes by default and that jq, JavaScript and most parsers reject."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any


def finite_or_none(value: Any) -> Any:
    """``value`` with every non-finite float (at any depth) replaced by None; tuples and sets
    become lists, NumPy scalars and arrays plain Python values."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, Mapping):
        return {key: finite_or_none(item) for key, item in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [finite_or_none(item) for item in value]
    if hasattr(value, "tolist"):  # NumPy scalar or array
        return finite_or_none(value.tolist())
    return value


def plain(value: Any) -> Any:
    """What json cannot write itself: NumPy values as Python ones, anything else as text."""
    return value.tolist() if hasattr(value, "tolist") else str(value)


def dumps(value: Any, indent: int | None = 2, default: Any = plain,
          separators: tuple[str, str] | None = None) -> str:
    """``value`` as strict JSON; objects json cannot write go through ``default``. The
    common case (every number finite) is written straight away, the rest after conversion."""
    try:
        return json.dumps(value, indent=indent, allow_nan=False, default=default,
                          separators=separators)
    except ValueError:  # a NaN or infinity somewhere
        return json.dumps(finite_or_none(value), indent=indent, allow_nan=False, default=default,
                          separators=separators)
