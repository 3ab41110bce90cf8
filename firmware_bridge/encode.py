"""Turning one published state into register values, and the state itself.

``Published`` is immutable: the loop builds a new one per tick and swaps it in with one
assignment; a server encodes it (once per state) into a register image it then serves, so a
request is always answered from one tick.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field

from appliance.estimator import Result, Status
from appliance.snapshot import Snapshot
from firmware_bridge.regmap import (
    LIMITS,
    MAP_VERSION,
    Block,
    CommandResult,
    Field,
    RegisterMap,
)

NAN_WORDS = (0x7FC0, 0x0000)  # float32 quiet NaN, high word first
DISABLED = Result({}, Status.DISABLED, 0.0, None, "disabled")


@dataclass(frozen=True, slots=True)
class Published:
    """What a server shows: the tick's snapshot, each block's sequence (heartbeat when its
    result last changed), latched faults, command outcome, counters."""

    snapshot: Snapshot | None
    sequences: Mapping[str, int] = field(default_factory=dict)
    faults: int = 0
    command_result: int = CommandResult.NONE
    commands_done: int = 0
    command_address: int = 0
    rejected: int = 0


def ordered(high: int, low: int, word_order: str) -> list[int]:
    """The two registers of a 32-bit value (bytes A B C D, A most significant) in
    ``word_order``: ABCD high word first, CDAB low word first, BADC and DCBA the same with the
    two bytes of each register swapped."""
    pair = [high, low] if word_order in ("ABCD", "BADC") else [low, high]
    if word_order in ("BADC", "DCBA"):
        pair = [((w & 0xFF) << 8) | (w >> 8) for w in pair]
    return pair


def words(value: float | int | None, dtype: str, word_order: str) -> list[int]:
    """Registers for one value: NaN or out-of-type integers are handled here (integers
    saturate at their type's range; a missing float is NaN). 16-bit values are big-endian
    whatever the word order."""
    if dtype == "float32":
        if value is None or not math.isfinite(float(value)):
            high, low = NAN_WORDS
        else:
            high, low = struct.unpack(">HH", struct.pack(">f", float(value)))
        return ordered(high, low, word_order)
    lo, hi = LIMITS[dtype]
    number = 0 if value is None else int(min(max(round(float(value)), lo), hi))
    if dtype in ("int16", "uint16"):
        return [number & 0xFFFF]
    raw = number & 0xFFFFFFFF
    return ordered(raw >> 16, raw & 0xFFFF, word_order)


class Encoder:
    """Builds register images (a list indexed by address) from ``Published`` states."""

    def __init__(self, register_map: RegisterMap) -> None:
        self.map = register_map
        self.size = max(c.address for c in register_map.commands) + 1
        self.map_id = register_map.identity()

    def image(self, state: Published) -> list[int]:
        image = [0] * self.size
        snapshot = state.snapshot
        if snapshot is None:
            return image
        order = self.map.word_order
        states = {e.name: e.enabled for e in snapshot.system.estimators}
        for block in self.map.blocks:
            if block.name == "system":
                values = self._system(block, state)
            else:
                result = snapshot.latest.get(block.name)
                if result is None and not states.get(block.name, True):
                    result = DISABLED  # configured with enabled = false
                values = self._estimator(block, result, state)
            at = block.base
            for fld in block.fields:
                chunk = words(values.get(fld.key), fld.dtype, order)
                image[at:at + len(chunk)] = chunk
                at += len(chunk)
        for fld in self.map.status_fields:
            image[fld.address] = int(self._command_status(fld, state)) & 0xFFFF
        for command in self.map.commands:
            if command.action == "enable":
                image[command.address] = int(states.get(command.estimator, False))
        return image

    def _command_status(self, fld: Field, state: Published) -> int:
        return {"command_result": state.command_result, "command_count": state.commands_done,
                "command_address": state.command_address}[fld.key]

    def _system(self, block: Block, state: Published) -> dict[str, float | int]:
        assert state.snapshot is not None
        return system_values(state.snapshot, self.map, self.map_id, state.faults, state.rejected)

    @staticmethod
    def _estimator(block: Block, result: Result | None, state: Published) -> dict[str, float | int]:
        return estimator_values(result, state.sequences.get(block.name, 0))


def system_values(snapshot: Snapshot, register_map: RegisterMap, map_id: int, faults: int = 0,
                  rejected: int = 0) -> dict[str, float | int]:
    """Field key -> value of the system block for ``snapshot`` (what a server shows; the soak's
    register check compares the registers it reads against it)."""
    system = snapshot.system
    values: dict[str, float | int] = {
        "map_version": MAP_VERSION, "map_id": map_id, "heartbeat": system.tick & 0xFFFF,
        "state": int(system.state), "faults": faults,
        "device_count": len(register_map.devices),
        "estimator_count": len(register_map.blocks) - 1, "zero": 0,
        "uptime": int(system.uptime_s), "wall": int(snapshot.wall), "rate": system.rate_hz,
        "target_rate": system.target_rate_hz, "worst": system.worst_tick_ms,
        "p99": system.p99_tick_ms, "overruns": system.overruns,
        "skipped": system.skipped_ticks, "estimator_errors": system.estimator_errors,
        "rejected": rejected,
    }
    counters = {"device_reconnects": sum(d.reconnects for d in system.devices), **system.counters}
    for name, value in counters.items():
        values[f"counter:{name}"] = value
    for index, device in enumerate(system.devices[:len(register_map.devices)]):
        values[f"device:{index}"] = int(device.state)
    return values


def estimator_values(result: Result | None, sequence: int) -> dict[str, float | int]:
    """Field key -> value of an estimator block showing ``result``, published at heartbeat
    ``sequence`` (no result yet: status NO_DATA, everything else 0)."""
    if result is None:
        return {"status": int(Status.NO_DATA), "quality": 0, "sequence": 0}
    values: dict[str, float | int] = {
        "status": int(result.status),
        "quality": round(min(max(float(result.quality), 0.0), 1.0) * 1000),
        "sequence": sequence,
        "data_time_s": 0, "data_time_ms": 0,
    }
    if result.data_time is not None:
        seconds = math.floor(result.data_time)
        values["data_time_s"] = seconds
        values["data_time_ms"] = min(999, int((result.data_time - seconds) * 1000))
    for name, value in result.values.items():
        values[f"value:{name}"] = value
    return values
