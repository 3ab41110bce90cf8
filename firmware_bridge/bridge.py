"""What one Modbus server serves: the published state (``appliance.outputs.state``) as registers.

The loop publishes each tick into the ``PublishedState`` (latched faults, sequences, commands).
The pymodbus ``SimDevice`` action (server thread) copies the requested range of the current
state's register image into the registers pymodbus replies from, just before each reply, and
turns command writes into commands by name. pymodbus 3.16 does not pass updates made to a
server context from outside its request path through to clients; this does.
"""

from __future__ import annotations

import contextvars
import logging
import time
from collections.abc import Callable

from pymodbus.constants import ExcCodes
from pymodbus.simulator import DataType, SimData, SimDevice

from appliance.outputs.state import CommandResult, Published, PublishedState, Refusal
from appliance.snapshot import Snapshot
from firmware_bridge.config import COMMAND_BASE
from firmware_bridge.encode import Encoder
from firmware_bridge.regmap import FREEZE_ADDRESS, FREEZE_S, RegisterMap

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


class Bridge:
    """Register map + the published state for one server. ``shared``: the appliance's state
    (it publishes each tick itself); without it the bridge keeps one of its own, published by
    ``publish`` (tests, benches)."""

    def __init__(self, register_map: RegisterMap,
                 command: Callable[[str, str, int], None] | None = None,
                 write_roles: tuple[str, ...] = (), shared: PublishedState | None = None) -> None:
        self.map = register_map
        self.write_roles = write_roles
        self.encoder = Encoder(register_map)
        self.published = shared or PublishedState(register_map.catalogue, command)
        self._owns = shared is None
        self._rejected = 0  # written by the server thread only
        self._image_key: tuple[Published, int] | None = None
        self._image: list[int] = []
        self._frozen: dict[object | None, tuple[list[int], float]] = {}  # server thread only
        self.publish_hook: Callable[[Snapshot], None] | None = None  # bench: time of publish

    @property
    def state(self) -> Published:
        return self.published.state

    # ---- loop thread
    def publish(self, snapshot: Snapshot) -> None:
        if self._owns:
            self.published.publish(snapshot)
        if self.publish_hook is not None:
            self.publish_hook(snapshot)

    # ---- server thread
    def image(self) -> list[int]:
        key = (self.published.state, self._rejected)
        if self._image_key is None or key[0] is not self._image_key[0] or key[1] != self._image_key[1]:
            self._image = self.encoder.image(*key)
            self._image_key = key
        return self._image

    def pending(self) -> bool:
        return self.published.pending()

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
            refused = self.published.refusal(command.name, value)
            if refused is not None:  # UNKNOWN: freeze inside a longer write
                self._rejected += 1
                return ExcCodes.ILLEGAL_ADDRESS if refused is Refusal.UNKNOWN else ExcCodes.ILLEGAL_VALUE
            batch.append((command.name, value))
        self.published.submit(batch)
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

