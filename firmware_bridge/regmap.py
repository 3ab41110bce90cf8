"""The register map, built from the estimators' declared outputs (never written by hand).

Layout (all addresses 0-based, one 16-bit register each):

- system block at 0: map identity, heartbeat, loop figures, device states (``SYSTEM_FIELDS``);
- one block per estimator instance at a stable base: each estimator *type* owns a range
  (``TYPE_SLOTS``), instances of that type take its 100-register slots in config order, or a
  fixed base from ``[outputs.modbus] block_bases``. A block is a header (status, quality, data
  time, sequence) then the declared values in declared order, so adding a value at the end of
  a block moves no other block;
- the command area at 9000 (holding registers only): result registers, then per estimator
  ten registers at ``9000 + base / 10`` (enable, then its declared commands).

The same blocks are input registers (function 4) and, with ``mirror_holding``, read-only
holding registers (function 3) at the same addresses.
"""

from __future__ import annotations

import binascii
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from appliance.errors import ConfigError
from appliance.estimator import CommandSpec, OutputSpec, estimator_class
from appliance.outputs.base import ApplianceInfo
from appliance.outputs.state import (  # the catalogue this map places; named here for its users
    CATALOGUE_VERSION,
    COUNTER_FAULTS,
    LIMITS,
    MAX_DEVICES,
    Catalogue,
    CommandDef,
    CommandResult,
    FaultBit,
    Value,
    ValueBlock,
    build_catalogue,
)
from firmware_bridge.config import BLOCK_STRIDE, COMMAND_BASE, ModbusConfig

__all__ = ["COUNTER_FAULTS", "LIMITS", "MAP_VERSION", "Block", "Command", "CommandResult",
           "FaultBit", "Field", "RegisterMap", "build_map", "map_for_config", "map_for_info",
           "place"]

MAP_VERSION = CATALOGUE_VERSION  # bumped when the layout rules (not the config) change
FREEZE_ADDRESS = COMMAND_BASE + 4  # holding register: freeze this connection's view
FREEZE_S = 10.0  # a freeze not released ends after this long

# estimator type -> first address of its range; instances take slots of BLOCK_STRIDE registers.
# Later estimator types add one line each; types not listed take slots from UNLISTED_BASE.
TYPE_SLOTS: dict[str, int] = {
    "scene_stats": 100,
    "illumination": 1000,
    "shadow": 2000,
    "eye": 3000,
    "egomotion": 4000,
    "gesture": 5000,
    "objects": 6000,
    "visitor": 7000,
}
TYPE_RANGE = 900  # registers each listed type owns from its slot (scene_stats: 100..999)
UNLISTED_BASE = 8000
HEADER_REGISTERS = 6
DEVICE_STATES_AT = 40  # system block: device state words from here
assert DEVICE_STATES_AT + MAX_DEVICES <= BLOCK_STRIDE
REGISTERS = {"float32": 2, "int32": 2, "uint32": 2, "int16": 1, "uint16": 1}
# the command area: acknowledge at COMMAND_BASE + 3, freeze at + 4, record at + 5 (its status
# at + 6, + 7), an estimator's at + base / 10
ACKNOWLEDGE_ADDRESS = COMMAND_BASE + 3
RECORD_ADDRESS = COMMAND_BASE + 5
APPLIANCE_COMMANDS = {"acknowledge": ACKNOWLEDGE_ADDRESS, "record": RECORD_ADDRESS}
SPARE_ADDRESSES = (COMMAND_BASE + 8, COMMAND_BASE + 9)  # further appliance-wide commands


@dataclass(frozen=True, slots=True)
class Field:
    """One register value: a catalogue value placed at ``address``."""

    value: Value
    address: int

    @property
    def name(self) -> str:
        return self.value.name

    @property
    def dtype(self) -> str:
        return self.value.dtype

    @property
    def unit(self) -> str:
        return self.value.unit

    @property
    def low(self) -> float:
        return self.value.low

    @property
    def high(self) -> float:
        return self.value.high

    @property
    def description(self) -> str:
        return self.value.description

    @property
    def key(self) -> str:
        """Where the number comes from (see ``encode``)."""
        return self.value.key

    @property
    def labels(self) -> tuple[str, ...]:
        return self.value.labels

    @property
    def registers(self) -> int:
        return REGISTERS[self.value.dtype]


@dataclass(frozen=True, slots=True)
class Block:
    """A contiguous run of read-only registers: the system block or one estimator's."""

    name: str
    type: str
    base: int
    fields: tuple[Field, ...]

    @property
    def size(self) -> int:
        last = self.fields[-1]
        return last.address + last.registers - self.base


@dataclass(frozen=True, slots=True)
class Command:
    """One command register (holding): a catalogue command placed at ``address``."""

    definition: CommandDef
    address: int

    @property
    def name(self) -> str:
        return self.definition.name

    @property
    def low(self) -> int:
        return self.definition.low

    @property
    def high(self) -> int:
        return self.definition.high

    @property
    def description(self) -> str:
        return self.definition.description

    @property
    def action(self) -> str:
        """``enable``, ``acknowledge``, ``freeze`` or the name of an estimator command."""
        return self.definition.action

    @property
    def estimator(self) -> str:
        """The estimator instance it acts on; empty for appliance-wide ones."""
        return self.definition.estimator


@dataclass(frozen=True, slots=True)
class RegisterMap:
    blocks: tuple[Block, ...]
    status_fields: tuple[Field, ...]  # read-only registers of the command area
    commands: tuple[Command, ...]
    word_order: str
    mirror_holding: bool
    allow_writes: bool
    devices: tuple[str, ...]
    catalogue: Catalogue
    by_address: Mapping[int, Command] = field(default_factory=dict)

    def block(self, name: str) -> Block:
        return next(b for b in self.blocks if b.name == name)

    def fields(self) -> list[Field]:
        return [f for b in self.blocks for f in b.fields]

    def identity(self) -> int:
        """CRC-16/CCITT of the layout (names, addresses, types): changes when any field moves."""
        layout: list[tuple[str | int, ...]] = [(f.name, f.address, f.dtype) for f in self.fields()]
        layout += [(f.name, f.address, f.dtype) for f in self.status_fields]
        layout += [(c.name, c.address, c.low, c.high) for c in self.commands]
        text = json.dumps([self.word_order, self.mirror_holding, layout])
        return binascii.crc_hqx(text.encode(), 0xFFFF)


def _system_block(values: ValueBlock) -> Block:
    fields, address = [], 0
    states = [v for v in values.values if v.key.startswith("device:")]
    for value in values.values:
        if value in states:
            continue
        fields.append(Field(value, address))
        address += REGISTERS[value.dtype]
    assert address <= DEVICE_STATES_AT
    for spare in range(address, DEVICE_STATES_AT):
        fields.append(Field(Value(f"system.reserved_{spare}", "uint16", "", 0, 0,
                                  "reserved, reads 0", "zero"), spare))
    fields += [Field(value, DEVICE_STATES_AT + index) for index, value in enumerate(states)]
    return Block("system", "system", 0, tuple(fields))


def _estimator_block(values: ValueBlock, base: int) -> Block:
    fields, address = [], base
    for value in values.values:
        fields.append(Field(value, address))
        address += REGISTERS[value.dtype]
    block = Block(values.name, values.type, base, tuple(fields))
    if block.size > BLOCK_STRIDE:
        raise ConfigError(f"outputs.modbus: estimator {values.name}: its block needs {block.size} "
                          f"registers, more than the {BLOCK_STRIDE} of a slot")
    return block


def _assign_bases(estimators: Mapping[str, tuple[str, tuple[OutputSpec, ...]]],
                  fixed: Mapping[str, int]) -> dict[str, int]:
    unknown = sorted(set(fixed) - set(estimators))
    if unknown:
        raise ConfigError(f"outputs.modbus.block_bases: no estimator {', '.join(unknown)}; "
                          f"estimators: {', '.join(estimators) or 'none'}")
    taken = {base: name for name, base in fixed.items()}
    bases = dict(fixed)
    # listed types first in config order, then unlisted ones sorted by type (stable order)
    order = sorted(estimators, key=lambda n: (estimators[n][0] not in TYPE_SLOTS,
                                              "" if estimators[n][0] in TYPE_SLOTS else estimators[n][0]))
    for name in order:
        type_name = estimators[name][0]
        if name in bases:
            continue
        start = TYPE_SLOTS.get(type_name, UNLISTED_BASE)
        end = start + TYPE_RANGE if type_name in TYPE_SLOTS else COMMAND_BASE
        base = start
        while base in taken and base < end:
            base += BLOCK_STRIDE
        if base >= end:
            raise ConfigError(f"outputs.modbus: no free block for estimator {name} in "
                              f"{start}..{end - 1}; give it one in block_bases")
        taken[base] = name
        bases[name] = base
    return bases


def _commands(catalogue: Catalogue, bases: Mapping[str, int]) -> tuple[tuple[Field, ...], list[Command]]:
    status = (
        Field(Value("command.result", "uint16", "", 0, 3, "result of the last command",
                    "command_result", ("0=none", "1=done", "2=failed", "3=pending")), COMMAND_BASE),
        Field(Value("command.count", "uint16", "", 0, 65535, "commands executed, wraps",
                    "command_count"), COMMAND_BASE + 1),
        Field(Value("command.address", "uint16", "", 0, 65535,
                    "register of the last command executed", "command_address"), COMMAND_BASE + 2),
        Field(Value("command.record_dropped", "uint16", "", 0, 65535,
                    "samples and results the recording dropped (its writer behind), since start, "
                    "saturates", "counter:record_dropped"), RECORD_ADDRESS + 1),
        Field(Value("command.record_megabytes", "uint16", "MB", 0, 65535,
                    "size of the recording being written, 10^6 bytes", "counter:record_megabytes"),
              RECORD_ADDRESS + 2),
    )
    freeze = CommandDef("command.freeze", 0, 1,
                        f"write 1: this connection's reads are answered from the tick of that "
                        f"moment (several blocks in separate requests then agree) until it writes "
                        f"0 or {FREEZE_S:.0f} s pass; reads 1 while frozen; accepted even with "
                        f"writes off", "freeze")
    result = [Command(freeze, FREEZE_ADDRESS)]
    offsets: dict[str, int] = {}
    for command in catalogue.commands:
        if not command.estimator:
            at = APPLIANCE_COMMANDS.get(command.action) or _spare_address(result)
        else:
            offset = offsets[command.estimator] = offsets.get(command.estimator, -1) + 1
            if offset > 9:
                raise ConfigError(f"outputs.modbus: estimator {command.estimator} declares "
                                  f"{offset} commands; the command area has room for 9")
            at = COMMAND_BASE + bases[command.estimator] // 10 + offset
        result.append(Command(command, at))
    return status, result


def _spare_address(placed: list[Command]) -> int:
    """An appliance-wide command without a fixed register: the first free of the spares."""
    taken = {c.address for c in placed}
    spare = next((a for a in SPARE_ADDRESSES if a not in taken), None)
    if spare is None:
        raise ConfigError("outputs.modbus: no spare register for another appliance-wide command "
                          "(give it one in regmap.APPLIANCE_COMMANDS)")
    return spare


def build_map(estimators: Mapping[str, tuple[str, tuple[OutputSpec, ...]]], devices: Sequence[str],
              settings: ModbusConfig | None = None,
              commands: Mapping[str, tuple[CommandSpec, ...]] | None = None) -> RegisterMap:
    """The map for these estimator instances (name -> (type, outputs)) and devices, in order.
    ``commands``: each instance's declared commands (default: from its class)."""
    if len(devices) > MAX_DEVICES:
        raise ConfigError(f"outputs.modbus: {len(devices)} devices; the system block has room "
                          f"for {MAX_DEVICES}")
    return place(build_catalogue(estimators, devices, commands), settings)


def place(catalogue: Catalogue, settings: ModbusConfig | None = None) -> RegisterMap:
    """The register map: ``catalogue``'s values and commands at addresses (see the module
    docstring), with the ``[outputs.modbus]`` settings."""
    settings = settings or ModbusConfig()
    estimators = {b.name: (b.type, ()) for b in catalogue.blocks[1:]}
    bases = _assign_bases(estimators, settings.bases())
    blocks = [_system_block(catalogue.blocks[0])]
    blocks += [_estimator_block(b, bases[b.name])
               for b in sorted(catalogue.blocks[1:], key=lambda b: bases[b.name])]
    status, command_list = _commands(catalogue, bases)
    command_list.sort(key=lambda c: c.address)
    return RegisterMap(tuple(blocks), status, tuple(command_list), settings.word_order,
                       settings.mirror_holding, settings.allow_writes, catalogue.devices,
                       catalogue, {c.address: c for c in command_list})


def map_for_info(info: ApplianceInfo, settings: ModbusConfig | None = None) -> RegisterMap:
    """The map for a running appliance, with ``settings`` (default: its ``[outputs.modbus]``)."""
    return build_map(info.estimators, info.devices, settings or info.section("modbus"))


def map_for_config(config: object) -> RegisterMap:
    """The map a config file gives (``fieldsense registers --config``), opening nothing."""
    estimators = {name: (spec.type, estimator_class(spec.type).declared_outputs(spec.params))
                  for name, spec in config.estimators.items()}  # type: ignore[attr-defined]
    settings = config.outputs.get("modbus")  # type: ignore[attr-defined]
    return build_map(estimators, tuple(config.devices), settings)  # type: ignore[attr-defined]
