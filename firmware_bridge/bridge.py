"""The state one Modbus server serves: published by the loop, read by the server's thread.

``publish`` (loop thread) runs the commands accepted since the last tick, then swaps in a new
immutable ``Published``. The pymodbus ``SimDevice`` action (server thread) copies the requested
range of the current state's register image into the registers pymodbus replies from, just
before each reply, and range-checks command writes. pymodbus 3.16 does not pass updates made to
a server context from outside its request path through to clients; this does.
"""

from __future__ import annotations

import contextvars
import logging
import queue
import time
from collections.abc import Callable
from typing import Any

from pymodbus.constants import ExcCodes
from pymodbus.simulator import DataType, SimData, SimDevice

from appliance.snapshot import ApplianceState, Snapshot
from drivers.base import HEALTHY_STATES
from firmware_bridge.config import COMMAND_BASE, ModbusConfig
from firmware_bridge.encode import Encoder, Published
from firmware_bridge.regmap import (
    COUNTER_FAULTS,
    FREEZE_ADDRESS,
    FREEZE_S,
    Command,
    CommandResult,
    FaultBit,
    RegisterMap,
)

log = logging.getLogger("fieldsense.bridge")
READ_CODES = (3, 4, 23)
# the Modbus/TCP Security role of the client whose request is being served (set per connection
# by the TLS gate; None over plain TCP and RTU)
CLIENT_ROLE: contextvars.ContextVar[str | None] = contextvars.ContextVar("modbus_client_role",
                                                                         default=None)
BIT_CODES = (1, 2, 5, 15)
# the connection whose request is being served (set per connection by the TCP gate; None over
# RTU, where one master polls): the key of a frozen view
CONNECTION: contextvars.ContextVar[object | None] = contextvars.ContextVar("modbus_connection",
                                                                          default=None)


def current_faults(snapshot: Snapshot, previous: Snapshot | None) -> int:
    """Fault bits present in this tick (counters that grew since the previous tick)."""
    system = snapshot.system
    bits = 0
    if previous is not None:
        if system.estimator_errors > previous.system.estimator_errors:
            bits |= FaultBit.ESTIMATOR_ERROR
        if system.overruns > previous.system.overruns:
            bits |= FaultBit.OVERRUN
        if sum(d.reconnects for d in system.devices) > sum(d.reconnects for d in previous.system.devices):
            bits |= FaultBit.DEVICE_RECONNECT
        for name, bit in COUNTER_FAULTS.items():
            if system.counters.get(name, 0) > previous.system.counters.get(name, 0):
                bits |= bit
    if any(d.state not in HEALTHY_STATES for d in system.devices):
        bits |= FaultBit.DEVICE_NOT_OK
    if system.state == ApplianceState.DEGRADED:
        bits |= FaultBit.DEGRADED
    return bits


class Bridge:
    """Register map + current state + command path for one server."""

    def __init__(self, register_map: RegisterMap,
                 command: Callable[[str, str, int], None] | None = None,
                 write_roles: tuple[str, ...] = ()) -> None:
        self.map = register_map
        self.write_roles = write_roles
        self.encoder = Encoder(register_map)
        self._command = command
        self._queue: queue.SimpleQueue[list[tuple[Command, int]]] = queue.SimpleQueue()
        self._state = Published(None)
        self._previous: Snapshot | None = None
        self._latest: dict[str, Any] = {}
        self._accepted = 0  # written by the server thread only
        self._rejected = 0  # written by the server thread only
        self._image_state: Published | None = None
        self._image: list[int] = []
        self._frozen: dict[object | None, tuple[list[int], float]] = {}  # server thread only
        self.publish_hook: Callable[[Snapshot], None] | None = None  # bench: time of publish

    @property
    def state(self) -> Published:
        return self._state

    # ---- loop thread
    def publish(self, snapshot: Snapshot) -> None:
        state = self._state
        result, done, address = state.command_result, state.commands_done, state.command_address
        faults = state.faults | current_faults(snapshot, self._previous)
        while True:
            try:
                batch = self._queue.get_nowait()
            except queue.Empty:
                break
            for command, value in batch:
                ok = self._execute(command, value)
                if command.action == "acknowledge" and ok:
                    faults = current_faults(snapshot, self._previous)
                result = CommandResult.DONE if ok else CommandResult.FAILED
                done, address = done + 1, command.address
        sequences = state.sequences
        changed = {name: snapshot.system.tick & 0xFFFF for name, r in snapshot.latest.items()
                   if self._latest.get(name) is not r}
        if changed:
            sequences = {**sequences, **changed}
            self._latest = dict(snapshot.latest)
        self._previous = snapshot
        self._state = Published(snapshot, sequences, faults, result, done, address,
                                self._rejected)
        if self.publish_hook is not None:
            self.publish_hook(snapshot)

    def _execute(self, command: Command, value: int) -> bool:
        if command.action == "acknowledge":
            log.info("modbus command: faults acknowledged")
            return True
        if self._command is None:
            log.error("modbus command %s=%d: this appliance takes no commands", command.name, value)
            return False
        try:
            self._command(command.action, command.estimator, value)
        except Exception as exc:  # an estimator's command code must not break the bridge
            log.error("modbus command %s=%d failed: %s", command.name, value, exc)
            return False
        log.info("modbus command %s=%d done", command.name, value)
        return True

    # ---- server thread
    def image(self) -> list[int]:
        state = self._state
        if state is not self._image_state:
            self._image = self.encoder.image(state)
            self._image_state = state
        return self._image

    def pending(self) -> bool:
        return self._accepted > self._state.commands_done

    async def action(self, function_code: int, start: int, address: int, count: int,
                     registers: list[int], values: list[int] | list[bool] | None) -> ExcCodes | None:
        """pymodbus SimDevice action: called before every reply, in the server thread."""
        if function_code in BIT_CODES:
            return ExcCodes.ILLEGAL_FUNCTION
        in_commands = address + count > COMMAND_BASE
        if in_commands and (function_code == 4 or address < COMMAND_BASE):
            return ExcCodes.ILLEGAL_ADDRESS  # the command area is holding registers only
        if function_code == 3 and not in_commands and not self.map.mirror_holding:
            return ExcCodes.ILLEGAL_ADDRESS
        if values is not None:
            return self._write(address, [int(v) for v in values])
        if function_code in READ_CODES:
            frozen = self._frozen_image()
            image = frozen if frozen is not None else self.image()
            offset = address - start
            registers[offset:offset + count] = image[address:address + count]
            if address <= COMMAND_BASE < address + count and self.pending():
                registers[COMMAND_BASE - start] = CommandResult.PENDING
            if address <= FREEZE_ADDRESS < address + count:
                registers[FREEZE_ADDRESS - start] = int(frozen is not None)
        return None

    def _frozen_image(self) -> list[int] | None:
        held = self._frozen.get(CONNECTION.get())
        if held is None:
            return None
        if time.monotonic() > held[1]:
            del self._frozen[CONNECTION.get()]
            return None
        return held[0]

    def _freeze(self, value: int) -> ExcCodes | None:
        """``command.freeze``: 1 keeps this connection's view at the current tick, 0 lets go."""
        if value not in (0, 1):
            self._rejected += 1
            return ExcCodes.ILLEGAL_VALUE
        now = time.monotonic()
        self._frozen = {k: v for k, v in self._frozen.items() if v[1] >= now}
        if value:
            self._frozen[CONNECTION.get()] = (self.image(), now + FREEZE_S)
        else:
            self._frozen.pop(CONNECTION.get(), None)
        return None

    def write(self, address: int, values: list[int]) -> ExcCodes | None:
        """A command write from another front end (OPC UA methods), checked and queued exactly
        as a Modbus write; the exception code a Modbus client would get, or None."""
        return self._write(address, values)

    @property
    def rejected(self) -> int:
        """Command writes refused so far (server thread)."""
        return self._rejected

    def note_rejected(self) -> None:
        """A write refused before ``_write`` saw it (a write function not served, a gap, a
        role check): the TCP/TLS connection counts it here."""
        self._rejected += 1

    def _write(self, address: int, values: list[int]) -> ExcCodes | None:
        if address == FREEZE_ADDRESS and len(values) == 1:
            return self._freeze(values[0])
        if self.write_roles and CLIENT_ROLE.get() not in self.write_roles:
            self._rejected += 1
            log.warning("modbus write at %d refused: client role %r is not in write_roles", address,
                        CLIENT_ROLE.get())
            return ExcCodes.ILLEGAL_FUNCTION  # what Modbus/TCP Security says for an unauthorised role
        batch = []
        for offset, value in enumerate(values):
            command = self.map.by_address.get(address + offset)
            if command is None or not self.map.allow_writes:
                self._rejected += 1
                return ExcCodes.ILLEGAL_ADDRESS
            if not command.low <= value <= command.high:
                self._rejected += 1
                log.warning("modbus write %s=%d refused: allowed %d..%d", command.name, value,
                            command.low, command.high)
                return ExcCodes.ILLEGAL_VALUE
            batch.append((command, value))
        self._accepted += len(batch)
        self._queue.put(batch)
        return None

    def device(self, unit_id: int) -> SimDevice:
        """A pymodbus SimDevice with this map's registers (gaps answer ILLEGAL ADDRESS). No
        block is marked read-only: pymodbus would refuse such writes before ``action`` sees
        them, uncounted; ``action`` refuses (and counts) every write but a command's."""
        blocks = [SimData(b.base, count=b.size, values=0, datatype=DataType.REGISTERS)
                  for b in self.map.blocks]
        for fld in self.map.status_fields:
            blocks.append(SimData(fld.address, values=0, datatype=DataType.REGISTERS))
        for command in self.map.commands:
            blocks.append(SimData(command.address, values=0, datatype=DataType.REGISTERS))
        return SimDevice(id=unit_id, simdata=blocks, action=self.action)


def settings_of(info: Any) -> ModbusConfig:
    """The ``[outputs.modbus]`` section of the appliance's config, or its defaults."""
    config = getattr(info, "config", None)
    outputs = getattr(config, "outputs", {}) if config is not None else {}
    return outputs.get("modbus") or ModbusConfig()
