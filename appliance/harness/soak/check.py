"""Register consistency during a soak: the real Modbus TCP server read by a real pymodbus client.

Two kinds of check, both decoding with the register map (``firmware_bridge.regmap``):

- **in-tick checks** (``RegisterCheck.on_tick``, a loop tick hook every ``check_s`` simulated
  seconds): the loop waits inside the hook while the client reads the system block and every
  estimator block, so what the server answers must be exactly this tick's snapshot: heartbeat,
  counters, device states, each block's status, quality, data time, sequence and values
  (float32 rounding allowed);
- **live reads** (``LiveReader``, a thread reading while the loop runs at full speed): every
  block read must be whole, i.e. match the result the loop published at the tick its
  ``sequence`` names, the heartbeat must only move forward and ``map_id`` never change.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from pymodbus.client import ModbusTcpClient

from appliance.estimator import Result
from appliance.snapshot import Snapshot
from firmware_bridge.decode import value
from firmware_bridge.encode import estimator_values, system_values, words
from firmware_bridge.regmap import Block, Field, RegisterMap

log = logging.getLogger("fieldsense.soak")
HISTORY = 4096  # ticks of published results remembered for live reads
UNCHECKED = {"faults"}  # latched bits: their own tests cover them
MAX_REPORTED = 20  # mismatch descriptions kept for the report


def decode(registers: list[int], fld: Field, base: int, word_order: str) -> float | int:
    """The value of ``fld`` in a block read starting at ``base``."""
    at = fld.address - base
    return value(fld, registers[at:at + fld.registers], word_order)


def same(read: float | int, wanted: float | int) -> bool:
    if isinstance(wanted, float) and math.isnan(wanted):
        return isinstance(read, float) and math.isnan(read)
    return read == wanted


def compare(block: Block, registers: list[int], wanted: Mapping[str, Any], word_order: str,
            value_keys_missing_ok: bool = True) -> list[str]:
    """Names of the fields whose registers differ from ``wanted`` (unknown keys are skipped)."""
    wrong = []
    for fld in block.fields:
        if fld.key in UNCHECKED or fld.key not in wanted:
            if fld.key.startswith("value:") and not value_keys_missing_ok:
                wrong.append(f"{fld.name} (no value published)")
            continue
        read = decode(registers, fld, block.base, word_order)
        # what the published value becomes in registers (float32 rounding, integer saturation)
        target = value(fld, words(wanted[fld.key], fld.dtype, word_order), word_order)
        if not same(read, target):
            wrong.append(f"{fld.name}: read {read!r}, published {target!r}")
    return wrong


@dataclass
class CheckFigures:
    """Counts for the report."""

    checks: int = 0  # in-tick rounds (system block + every estimator block)
    blocks_read: int = 0
    fields_checked: int = 0
    mismatches: int = 0
    heartbeat_errors: int = 0
    map_id_changes: int = 0
    read_errors: int = 0
    live_reads: int = 0
    live_torn: int = 0
    live_unmatched: int = 0  # sequence older than the history (not a failure, not checked)
    live_heartbeat_backwards: int = 0
    examples: list[str] = field(default_factory=list)

    def note(self, text: str) -> None:
        if len(self.examples) < MAX_REPORTED:
            self.examples.append(text)
        log.error("soak register check: %s", text)


@dataclass(frozen=True, slots=True)
class Published:
    """What a block shows of a result (not its extras: label images would fill memory)."""

    tick: int
    result: Result


class History:
    """Per estimator: the results published in the last ``HISTORY`` ticks (always at least the
    current one), found by block sequence (tick & 0xFFFF)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._seen: dict[str, Result] = {}
        self._by_sequence: dict[str, OrderedDict[int, Published]] = {}
        self.sequences: dict[str, int] = {}  # estimator -> sequence of its current result

    def record(self, snapshot: Snapshot) -> None:
        tick = snapshot.system.ticks_run
        with self._lock:
            for name, result in snapshot.latest.items():
                if self._seen.get(name) is result:
                    continue
                self._seen[name] = result
                self.sequences[name] = tick & 0xFFFF
                entries = self._by_sequence.setdefault(name, OrderedDict())
                entries.pop(tick & 0xFFFF, None)
                entries[tick & 0xFFFF] = Published(tick, replace(result, extra={}))
                while len(entries) > 1 and next(iter(entries.values())).tick < tick - HISTORY:
                    entries.popitem(last=False)

    def at(self, name: str, sequence: int) -> Result | None:
        with self._lock:
            entry = self._by_sequence.get(name, {}).get(sequence)
        return None if entry is None else entry.result

    def size(self) -> int:
        with self._lock:
            return sum(len(e) for e in self._by_sequence.values())


class RegisterReader:
    """A pymodbus TCP client reading whole blocks of one register map."""

    def __init__(self, register_map: RegisterMap, host: str, port: int, unit_id: int) -> None:
        self.map = register_map
        self.unit_id = unit_id or 1
        self.client = ModbusTcpClient(host, port=port, timeout=5)
        if not self.client.connect():
            raise ConnectionError(f"cannot connect to the Modbus TCP server at {host}:{port}")

    def read(self, block: Block) -> list[int]:
        response = self.client.read_input_registers(block.base, count=block.size,
                                                    device_id=self.unit_id)
        if response.isError():
            raise ConnectionError(f"reading block {block.name} at {block.base}: {response}")
        return list(response.registers)

    def close(self) -> None:
        self.client.close()


class RegisterCheck:
    """Tick hook: every ``check_s`` simulated seconds, read every block and compare."""

    def __init__(self, appliance: Any, check_s: float, live: bool = True) -> None:
        self.appliance = appliance
        self.check_s = check_s
        self.live_wanted = live
        self.figures = CheckFigures()
        self.history = History()
        self.server = next((o for o in appliance.outputs if type(o).__name__ == "ModbusTcpOutput"),
                           None)
        self.reader: RegisterReader | None = None
        self.live: LiveReader | None = None
        self._next = 0.0
        self._last_tick: int | None = None
        self._map_id: int | None = None

    @property
    def enabled(self) -> bool:
        return self.server is not None

    def on_tick(self, snapshot: Snapshot) -> None:
        if self.server is None:
            return
        self.history.record(snapshot)
        now = self.appliance.clock.now()
        if now < self._next:
            return
        self._next = now + self.check_s
        try:
            if self.reader is None and not self._connect():
                return
            self._check(snapshot)
        except (ConnectionError, OSError) as exc:
            self.figures.read_errors += 1
            self.figures.note(f"tick {snapshot.system.ticks_run}: {exc}")

    def _connect(self) -> bool:
        address = self.server.address
        if address is None:
            return False  # not listening yet: try at the next check
        bridge = self.server.bridge
        self.reader = RegisterReader(bridge.map, "127.0.0.1", address[1], self.server.config.unit_id)
        if self.live_wanted:
            self.live = LiveReader(RegisterReader(bridge.map, "127.0.0.1", address[1],
                                                  self.server.config.unit_id),
                                   self.history, self.figures)
            self.live.start()
        return True

    def _check(self, snapshot: Snapshot) -> None:
        assert self.reader is not None
        reg_map, figures = self.reader.map, self.figures
        order = reg_map.word_order
        figures.checks += 1
        tick = snapshot.system.ticks_run
        for block in reg_map.blocks:
            registers = self.reader.read(block)
            figures.blocks_read += 1
            if block.name == "system":
                wanted = system_values(snapshot, reg_map, reg_map.identity())
                self._check_identity(block, registers, tick)
            else:
                result = snapshot.latest.get(block.name)
                wanted = estimator_values(result, self.history.sequences.get(block.name, 0))
            figures.fields_checked += sum(1 for f in block.fields if f.key in wanted)
            wrong = compare(block, registers, wanted, order)
            if wrong:
                figures.mismatches += len(wrong)
                figures.note(f"tick {tick} block {block.name}: {'; '.join(wrong[:3])}")
        self._last_tick = tick

    def _check_identity(self, block: Block, registers: list[int], tick: int) -> None:
        fields = {f.key: f for f in block.fields}
        map_id = decode(registers, fields["map_id"], block.base, self.reader.map.word_order)
        if self._map_id is not None and map_id != self._map_id:
            self.figures.map_id_changes += 1
            self.figures.note(f"tick {tick}: map_id changed {self._map_id} -> {map_id}")
        self._map_id = int(map_id)
        heartbeat = decode(registers, fields["heartbeat"], block.base, self.reader.map.word_order)
        if self._last_tick is not None:
            advanced = (int(heartbeat) - self._last_tick) & 0xFFFF
            if advanced != (tick - self._last_tick) & 0xFFFF or advanced == 0:
                self.figures.heartbeat_errors += 1
                self.figures.note(f"tick {tick}: heartbeat advanced {advanced}, "
                                  f"{tick - self._last_tick} ticks ran")

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()
        if self.reader is not None:
            self.reader.close()


class LiveReader(threading.Thread):
    """Reads blocks in turn while the loop runs; every block must be one tick's."""

    def __init__(self, reader: RegisterReader, history: History, figures: CheckFigures,
                 pause_s: float = 0.02) -> None:
        super().__init__(name="soak-live-reader", daemon=True)
        self.reader, self.history, self.figures, self.pause_s = reader, history, figures, pause_s
        self._stop_event = threading.Event()

    def run(self) -> None:
        blocks = self.reader.map.blocks
        order = self.reader.map.word_order
        heartbeat: int | None = None
        map_id: int | None = None
        index = 0
        try:
            while not self._stop_event.wait(self.pause_s):
                block = blocks[index % len(blocks)]
                index += 1
                try:
                    registers = self.reader.read(block)
                except (ConnectionError, OSError) as exc:
                    self.figures.read_errors += 1
                    self.figures.note(f"live read of {block.name}: {exc}")
                    continue
                self.figures.live_reads += 1
                if block.name == "system":
                    heartbeat, map_id = self._system(block, registers, heartbeat, map_id)
                else:
                    self._estimator(block, registers, order)
        finally:
            self.reader.close()

    def _system(self, block: Block, registers: list[int], heartbeat: int | None,
                map_id: int | None) -> tuple[int, int]:
        fields = {f.key: f for f in block.fields}
        order = self.reader.map.word_order
        now = int(decode(registers, fields["heartbeat"], block.base, order))
        ident = int(decode(registers, fields["map_id"], block.base, order))
        if heartbeat is not None and (now - heartbeat) & 0xFFFF > 0x8000:
            self.figures.live_heartbeat_backwards += 1
            self.figures.note(f"live: heartbeat went back from {heartbeat} to {now}")
        if map_id is not None and ident != map_id:
            self.figures.map_id_changes += 1
            self.figures.note(f"live: map_id changed {map_id} -> {ident}")
        return now, ident

    def _estimator(self, block: Block, registers: list[int], order: str) -> None:
        fields = {f.key: f for f in block.fields}
        sequence = int(decode(registers, fields["sequence"], block.base, order))
        if sequence == 0:
            return  # no result yet
        result = self.history.at(block.name, sequence)
        if result is None:
            self.figures.live_unmatched += 1
            return
        wrong = compare(block, registers, estimator_values(result, sequence), order)
        if wrong:
            self.figures.live_torn += 1
            self.figures.note(f"live: block {block.name} sequence {sequence} is torn: "
                              f"{'; '.join(wrong[:3])}")

    def stop(self) -> None:
        self._stop_event.set()
        self.join(timeout=10.0)
