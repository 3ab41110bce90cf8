"""Turning one published state (``appliance.outputs.state.Published``) into register values.

``Published`` is immutable: the loop builds a new one per tick and swaps it in with one
assignment; a server encodes it (once per state) into a register image it then serves, so a
request is always answered from one tick.
"""

from __future__ import annotations

import math
import struct

from appliance.estimator import Result, Status
from appliance.outputs.state import Published, estimator_values
from appliance.outputs.state import system_values as catalogue_values
from appliance.snapshot import Snapshot
from firmware_bridge.regmap import LIMITS, Block, Field, RegisterMap

__all__ = ["Encoder", "Published", "estimator_values", "system_values", "words"]
NAN_WORDS = (0x7FC0, 0x0000)  # float32 quiet NaN, high word first
DISABLED = Result({}, Status.DISABLED, 0.0, None, "disabled")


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

    def image(self, state: Published, rejected: int = 0) -> list[int]:
        """The registers showing ``state``; ``rejected``: this server's refused writes."""
        image = [0] * self.size
        snapshot = state.snapshot
        if snapshot is None:
            return image
        order = self.map.word_order
        states = {e.name: e.enabled for e in snapshot.system.estimators}
        for block in self.map.blocks:
            if block.name == "system":
                values = system_values(snapshot, self.map, self.map_id, state.faults, rejected)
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
            elif command.action == "record":
                left = snapshot.system.counters.get("record_seconds_left", 0)
                image[command.address] = min(int(left), 0xFFFF)
        return image

    def _command_status(self, fld: Field, state: Published) -> int:
        if fld.key.startswith("counter:"):  # the recording's status (appliance.recording.live)
            counters = state.snapshot.system.counters if state.snapshot else {}
            if fld.key == "counter:record_megabytes":
                return min(counters.get("record_bytes", 0) // 1_000_000, 0xFFFF)
            return min(int(counters.get(fld.key.removeprefix("counter:"), 0)), 0xFFFF)
        command = next((c for c in self.map.commands if c.name == state.last_command), None)
        return {"command_result": state.command_result, "command_count": state.commands_done,
                "command_address": command.address if command else 0}[fld.key]

    @staticmethod
    def _estimator(block: Block, result: Result | None, state: Published) -> dict[str, float | int]:
        return estimator_values(result, state.sequences.get(block.name, 0))


def system_values(snapshot: Snapshot, register_map: RegisterMap, map_id: int, faults: int = 0,
                  rejected: int = 0) -> dict[str, float | int]:
    """Field key -> value of the system block for ``snapshot`` (what a server shows; the soak's
    register check compares the registers it reads against it)."""
    return catalogue_values(snapshot, len(register_map.devices), len(register_map.blocks) - 1,
                            map_id, faults, rejected)
