"""The named values MQTT (Sparkplug B) and OPC UA publish, taken from the catalogue.

The catalogue (``state.Catalogue``) is the one source of names, types, units, ranges and
labels, for the Modbus register map too: each of its values is a point here, except the data
time words, which travel as each value's timestamp (Sparkplug metric timestamp, OPC UA
SourceTimestamp). Numbers come from the same functions that fill the registers
(``state.system_values``, ``state.estimator_values``), so every protocol shows the same ones.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from appliance.estimator import Status
from appliance.outputs.state import (
    LIMITS,
    Catalogue,
    Published,
    Value,
    estimator_values,
    system_values,
)

AS_TIMESTAMP = ("data_time", "data_time_ms")  # header words carried as the values' time


@dataclass(frozen=True, slots=True)
class Point:
    """One published value: ``block`` is ``system`` or an estimator instance; ``name`` is the
    field's name inside it (``heartbeat``, ``device.cam.state``, ``sun_azimuth``)."""

    block: str
    name: str
    field: Value

    @property
    def path(self) -> str:
        """``block/name`` with dots of device fields as folders (``system/device/cam/state``)."""
        return f"{self.block}/{self.name.replace('.', '/')}"


def points(catalogue: Catalogue) -> dict[str, tuple[Point, ...]]:
    """Block name -> its points, in catalogue order (system first)."""
    table = {}
    for block in catalogue.blocks:
        named = ((v.name.removeprefix(f"{block.name}."), v) for v in block.values)
        table[block.name] = tuple(Point(block.name, short, v) for short, v in named
                                  if short not in AS_TIMESTAMP)
    return table


def typed(fld: Value, value: float | int | None) -> float | int | None:
    """A value as its field's type: float32 as float (None when missing or not finite),
    integers saturated at their type's range as the registers are."""
    if value is None:
        return None
    if fld.dtype == "float32":
        number = float(value)
        return number if math.isfinite(number) else None
    low, high = LIMITS[fld.dtype]
    return int(min(max(round(float(value)), low), high))


@dataclass(frozen=True, slots=True)
class BlockValues:
    """One block's values now: point name -> value (None: no value), its result status
    (None for the system block) and the data time (epoch s, None when unknown)."""

    values: Mapping[str, float | int | None]
    status: Status | None
    data_time: float | None


def block_values(state: Published, catalogue: Catalogue, table: Mapping[str, tuple[Point, ...]],
                 map_id: int, rejected: int = 0) -> dict[str, BlockValues]:
    """Every block's values in ``state``; ``map_id`` is the catalogue's identity, ``rejected``
    the commands this front end refused."""
    snapshot = state.snapshot
    assert snapshot is not None
    out: dict[str, BlockValues] = {}
    raw = system_values(snapshot, len(catalogue.devices), len(catalogue.blocks) - 1,
                        map_id, state.faults, rejected)
    out["system"] = BlockValues({p.name: typed(p.field, raw.get(p.field.key))
                                 for p in table["system"]}, None, snapshot.wall)
    enabled = {e.name: e.enabled for e in snapshot.system.estimators}
    for name, pts in table.items():
        if name == "system":
            continue
        result = snapshot.latest.get(name)
        raw = estimator_values(result, state.sequences.get(name, 0))
        if result is None and not enabled.get(name, True):
            status = Status.DISABLED
            raw["status"] = int(status)
        else:
            status = result.status if result is not None else Status.NO_DATA
        out[name] = BlockValues({p.name: typed(p.field, raw.get(p.field.key)) for p in pts},
                                status, result.data_time if result is not None else None)
    return out
