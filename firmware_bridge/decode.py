"""Register values back into named values: the reading side of ``encode`` (status, soak checks).

Each block is read whole in one request, so its values come from one tick. Conversion is
pymodbus's own ``convert_from_registers``; labels turn state words back into names.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from pymodbus.client.mixin import ModbusClientMixin

from firmware_bridge.regmap import Block, Field

DATATYPES = {
    "float32": ModbusClientMixin.DATATYPE.FLOAT32,
    "int32": ModbusClientMixin.DATATYPE.INT32,
    "uint32": ModbusClientMixin.DATATYPE.UINT32,
    "int16": ModbusClientMixin.DATATYPE.INT16,
    "uint16": ModbusClientMixin.DATATYPE.UINT16,
}


def value(fld: Field, registers: Sequence[int], word_order: str) -> float | int:
    """One field from its registers (NaN for a missing float32), in any of the word orders
    ``encode.ordered`` writes (byte-swapped ones are swapped back first)."""
    words = list(registers)
    if fld.registers == 2 and word_order in ("BADC", "DCBA"):
        words = [((w & 0xFF) << 8) | (w >> 8) for w in words]
    big = word_order in ("ABCD", "BADC") or fld.registers == 1
    order: Literal["big", "little"] = "big" if big else "little"
    decoded = ModbusClientMixin.convert_from_registers(words, DATATYPES[fld.dtype], order)
    if not isinstance(decoded, int | float):  # the map holds numeric fields only
        raise TypeError(f"{fld.name}: {fld.dtype} decodes to {type(decoded).__name__}")
    return decoded


def decode_block(block: Block, registers: Sequence[int], word_order: str) -> dict[str, float | int]:
    """``registers`` read from ``block.base`` on -> {field name: value} (``system.heartbeat``)."""
    if len(registers) < block.size:
        raise ValueError(f"block {block.name}: {len(registers)} registers, needs {block.size}")
    values = {}
    for fld in block.fields:
        at = fld.address - block.base
        values[fld.name] = value(fld, registers[at:at + fld.registers], word_order)
    return values


def label(fld: Field, number: float | int) -> str:
    """The name a labelled field's value stands for (``2`` -> ``ok``), else the number."""
    prefix = f"{int(number)}=" if not (isinstance(number, float) and math.isnan(number)) else None
    for text in fld.labels:
        if prefix and text.startswith(prefix):
            return text[len(prefix):]
    return str(number)
