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
from appliance.estimator import CommandSpec, OutputSpec, Status, estimator_class
from appliance.snapshot import ApplianceState
from drivers.base import DeviceState
from firmware_bridge.config import BLOCK_STRIDE, COMMAND_BASE, ModbusConfig

MAP_VERSION = 1  # bumped when the layout rules (not the config) change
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
}
TYPE_RANGE = 900  # registers each listed type owns from its slot (scene_stats: 100..999)
UNLISTED_BASE = 6000
HEADER_REGISTERS = 6
DEVICE_STATES_AT = 40  # system block: device state words from here
MAX_DEVICES = BLOCK_STRIDE - DEVICE_STATES_AT
REGISTERS = {"float32": 2, "int32": 2, "uint32": 2, "int16": 1, "uint16": 1}
LIMITS = {"int16": (-(2**15), 2**15 - 1), "uint16": (0, 2**16 - 1),
          "int32": (-(2**31), 2**31 - 1), "uint32": (0, 2**32 - 1)}


class CommandResult:
    """Values of the ``command_result`` register."""

    NONE = 0  # no command since start
    DONE = 1
    FAILED = 2  # accepted, but the appliance refused it (see the log)
    PENDING = 3  # accepted, runs at the next loop tick


class FaultBit:
    """Bits of the latched ``fault_flags`` word (cleared by ``acknowledge_faults``)."""

    ESTIMATOR_ERROR = 1
    OVERRUN = 2
    DEVICE_NOT_OK = 4
    DEGRADED = 8
    CLOCK_STEP = 16  # the wall clock stepped (NTP)
    OUTPUT_ERROR = 32  # an output failed to write (disk full) or dropped lines
    MODBUS_THROTTLED = 64  # a Modbus client went over its request rate
    MODBUS_MALFORMED = 128  # a Modbus client sent a malformed frame
    LINE_NOISE = 256  # a serial device sent bytes that were not records (skipped, resynced)
    DEVICE_RECONNECT = 512  # a device was reopened


# counter (SystemStatus.counters key) -> the fault bit latched when it grows between ticks
COUNTER_FAULTS: dict[str, int] = {
    "clock_steps": FaultBit.CLOCK_STEP,
    "output_write_errors": FaultBit.OUTPUT_ERROR,
    "output_lines_dropped": FaultBit.OUTPUT_ERROR,
    "mqtt_records_dropped": FaultBit.OUTPUT_ERROR,  # [outputs.mqtt] store-and-forward bound hit
    "modbus_throttled": FaultBit.MODBUS_THROTTLED,
    "modbus_malformed": FaultBit.MODBUS_MALFORMED,
    "serial_skipped_bytes": FaultBit.LINE_NOISE,
}  # DEVICE_RECONNECT: from the devices' own reconnect counts


@dataclass(frozen=True, slots=True)
class Field:
    """One value in the map. ``key`` says where the value comes from (see ``encode``)."""

    name: str
    address: int
    dtype: str
    unit: str
    low: float
    high: float
    description: str
    key: str
    labels: tuple[str, ...] = ()

    @property
    def registers(self) -> int:
        return REGISTERS[self.dtype]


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
    """One command register (holding). ``action`` is ``enable``, ``acknowledge`` or the name
    of an estimator command; ``estimator`` is empty for appliance-wide ones."""

    name: str
    address: int
    low: int
    high: int
    description: str
    action: str
    estimator: str = ""


@dataclass(frozen=True, slots=True)
class RegisterMap:
    blocks: tuple[Block, ...]
    status_fields: tuple[Field, ...]  # read-only registers of the command area
    commands: tuple[Command, ...]
    word_order: str
    mirror_holding: bool
    allow_writes: bool
    devices: tuple[str, ...]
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


def _labels(enum: type) -> tuple[str, ...]:
    return tuple(f"{m.value}={m.name.lower()}" for m in enum)  # type: ignore[attr-defined]  # enum is an Enum class; type[Enum] is not iterable to mypy


# system block: (name, dtype, unit, low, high, description, key, labels); consecutive addresses
SYSTEM_FIELDS: tuple[tuple[str, str, str, float, float, str, str, tuple[str, ...]], ...] = (
    ("map_version", "uint16", "", 0, 65535, "layout rules version (this document)", "map_version", ()),
    ("heartbeat", "uint16", "", 0, 65535, "loop ticks executed, wraps at 65536", "heartbeat", ()),
    ("appliance_state", "uint16", "", 0, 3, "appliance state", "state", _labels(ApplianceState)),
    ("fault_flags", "uint16", "", 0, 1023, "latched faults since the last acknowledge: "
     "1 estimator error, 2 loop overrun, 4 device not OK (a first open still within its "
     "grace is not), 8 degraded, 16 clock step, 32 output write error or lines dropped, "
     "64 Modbus client throttled, 128 malformed Modbus frame, 256 serial line noise, "
     "512 device reconnected", "faults", ()),
    ("map_id", "uint16", "", 0, 65535, "CRC-16/CCITT of this map's layout: changes when any "
     "address moves", "map_id", ()),
    ("device_count", "uint16", "", 0, MAX_DEVICES, "devices configured", "device_count", ()),
    ("estimator_count", "uint16", "", 0, 100, "estimator instances configured",
     "estimator_count", ()),
    ("modbus_refused", "uint16", "", 0, 65535, "Modbus TCP/TLS connections refused (not "
     "allowed, limit reached with none idle, TLS handshake failed), all servers, saturates",
     "counter:modbus_refused", ()),
    ("uptime", "uint32", "s", 0, 2**32 - 1, "seconds since the loop started", "uptime", ()),
    ("wall_time", "uint32", "s", 0, 2**32 - 1, "appliance clock, Unix seconds", "wall", ()),
    ("loop_rate", "float32", "Hz", 0, 1000, "measured loop tick rate", "rate", ()),
    ("target_rate", "float32", "Hz", 0, 1000, "configured loop tick rate", "target_rate", ()),
    ("worst_tick", "float32", "ms", 0, 1e6, "longest tick over the recent window", "worst", ()),
    ("p99_tick", "float32", "ms", 0, 1e6, "99th percentile tick time, recent window", "p99", ()),
    ("overruns", "uint32", "", 0, 2**32 - 1, "ticks that overran their deadline", "overruns", ()),
    ("skipped_ticks", "uint32", "", 0, 2**32 - 1, "ticks skipped after overruns", "skipped", ()),
    ("estimator_errors", "uint32", "", 0, 2**32 - 1, "estimator steps that raised",
     "estimator_errors", ()),
    ("commands_rejected", "uint32", "", 0, 2**32 - 1, "writes refused (writes off, no "
     "command there, value out of range, role not allowed; this server)", "rejected", ()),
    ("clock_steps", "uint16", "", 0, 65535, "wall-clock steps (NTP) detected by the loop, "
     "saturates", "counter:clock_steps", ()),
    ("device_reconnects", "uint16", "", 0, 65535, "device reopenings after a failure or stall, "
     "all devices, saturates", "counter:device_reconnects", ()),
    ("serial_skipped_bytes", "uint32", "", 0, 2**32 - 1, "bytes of serial devices skipped as "
     "line noise while resynchronising", "counter:serial_skipped_bytes", ()),
    ("output_lines_held", "uint16", "", 0, 65535, "JSON-lines records waiting to be written "
     "(now; saturates)", "counter:output_lines_held", ()),
    ("output_write_errors", "uint16", "", 0, 65535, "failed output writes (disk full, ...), "
     "saturates", "counter:output_write_errors", ()),
    ("output_lines_dropped", "uint32", "", 0, 2**32 - 1, "JSON-lines records dropped because "
     "the queue was full", "counter:output_lines_dropped", ()),
    ("modbus_throttled", "uint32", "", 0, 2**32 - 1, "Modbus TCP requests over a rate limit "
     "(delayed), all servers", "counter:modbus_throttled", ()),
    ("modbus_malformed", "uint32", "", 0, 2**32 - 1, "malformed Modbus TCP frames (bad MBAP "
     "header or length, unknown function, truncated), all servers", "counter:modbus_malformed", ()),
)

HEADER: tuple[tuple[str, str, str, float, float, str, str, tuple[str, ...]], ...] = (
    ("status", "uint16", "", 0, 6, "result status", "status", _labels(Status)),
    ("quality", "uint16", "1/1000", 0, 1000, "result quality, per mille", "quality", ()),
    ("data_time", "uint32", "s", 0, 2**32 - 1, "time of the data used, Unix seconds",
     "data_time_s", ()),
    ("data_time_ms", "uint16", "ms", 0, 999, "milliseconds part of data_time", "data_time_ms", ()),
    ("sequence", "uint16", "", 0, 65535, "heartbeat of the tick that published this result "
     "(a whole-block read never mixes two ticks)", "sequence", ()),
)


def _system_block(devices: Sequence[str]) -> Block:
    fields, address = [], 0
    for name, dtype, unit, low, high, text, key, labels in SYSTEM_FIELDS:
        fields.append(Field(f"system.{name}", address, dtype, unit, low, high, text, key, labels))
        address += REGISTERS[dtype]
    assert address <= DEVICE_STATES_AT
    for spare in range(address, DEVICE_STATES_AT):
        fields.append(Field(f"system.reserved_{spare}", spare, "uint16", "", 0, 0,
                            "reserved, reads 0", "zero"))
    for index, device in enumerate(devices):
        fields.append(Field(f"system.device.{device}.state", DEVICE_STATES_AT + index, "uint16",
                            "", 0, 6, f"state of device {device}", f"device:{index}",
                            _labels(DeviceState)))
    return Block("system", "system", 0, tuple(fields))


def _estimator_block(name: str, type_name: str, base: int, outputs: Sequence[OutputSpec]) -> Block:
    fields, address = [], base
    for field_name, dtype, unit, low, high, text, key, labels in HEADER:
        fields.append(Field(f"{name}.{field_name}", address, dtype, unit, low, high, text, key, labels))
        address += REGISTERS[dtype]
    for spec in outputs:
        labels = tuple(f"{i}={label}" for i, label in enumerate(spec.labels))
        fields.append(Field(f"{name}.{spec.name}", address, spec.dtype, spec.unit, spec.low,
                            spec.high, spec.description, f"value:{spec.name}", labels))
        address += REGISTERS[spec.dtype]
    block = Block(name, type_name, base, tuple(fields))
    if block.size > BLOCK_STRIDE:
        raise ConfigError(f"outputs.modbus: estimator {name}: its block needs {block.size} "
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


def _commands(estimators: Mapping[str, tuple[str, tuple[OutputSpec, ...]]], bases: Mapping[str, int],
              commands: Mapping[str, tuple[CommandSpec, ...]]) -> tuple[tuple[Field, ...], list[Command]]:
    status = (
        Field("command.result", COMMAND_BASE, "uint16", "", 0, 3, "result of the last command",
              "command_result", ("0=none", "1=done", "2=failed", "3=pending")),
        Field("command.count", COMMAND_BASE + 1, "uint16", "", 0, 65535,
              "commands executed, wraps", "command_count"),
        Field("command.address", COMMAND_BASE + 2, "uint16", "", 0, 65535,
              "register of the last command executed", "command_address"),
    )
    result = [Command("command.acknowledge_faults", COMMAND_BASE + 3, 1, 1,
                      "write 1: clear the latched fault_flags (faults still present stay set)",
                      "acknowledge"),
              Command("command.freeze", FREEZE_ADDRESS, 0, 1,
                      f"write 1: this connection's reads are answered from the tick of that "
                      f"moment (several blocks in separate requests then agree) until it writes 0 "
                      f"or {FREEZE_S:.0f} s pass; reads 1 while frozen; accepted even with writes off",
                      "freeze")]
    for name in estimators:
        at = COMMAND_BASE + bases[name] // 10
        result.append(Command(f"{name}.enable", at, 0, 1,
                              f"1: run {name}, 0: stop it (its block then reads status disabled); "
                              "reads the current state", "enable", name))
        specs = commands.get(name, ())
        if len(specs) > 9:
            raise ConfigError(f"outputs.modbus: estimator {name} declares {len(specs)} commands; "
                              "the command area has room for 9")
        for offset, spec in enumerate(specs, start=1):
            result.append(Command(f"{name}.{spec.name}", at + offset, spec.low, spec.high,
                                  spec.description, spec.name, name))
    return status, result


def build_map(estimators: Mapping[str, tuple[str, tuple[OutputSpec, ...]]], devices: Sequence[str],
              settings: ModbusConfig | None = None,
              commands: Mapping[str, tuple[CommandSpec, ...]] | None = None) -> RegisterMap:
    """The map for these estimator instances (name -> (type, outputs)) and devices, in order.
    ``commands``: each instance's declared commands (default: from its class)."""
    settings = settings or ModbusConfig()
    if len(devices) > MAX_DEVICES:
        raise ConfigError(f"outputs.modbus: {len(devices)} devices; the system block has room "
                          f"for {MAX_DEVICES}")
    if commands is None:
        commands = {name: estimator_class(type_name).commands
                    for name, (type_name, _) in estimators.items()}
    bases = _assign_bases(estimators, settings.bases())
    blocks = [_system_block(devices)]
    for name, (type_name, outputs) in sorted(estimators.items(), key=lambda item: bases[item[0]]):
        blocks.append(_estimator_block(name, type_name, bases[name], outputs))
    status, command_list = _commands(estimators, bases, commands)
    command_list.sort(key=lambda c: c.address)
    return RegisterMap(tuple(blocks), status, tuple(command_list), settings.word_order,
                       settings.mirror_holding, settings.allow_writes, tuple(devices),
                       {c.address: c for c in command_list})


def map_for_info(info: object, settings: ModbusConfig | None) -> RegisterMap:
    """The map for a running appliance (``appliance.outputs.ApplianceInfo``)."""
    return build_map(info.estimators, info.devices, settings)  # type: ignore[attr-defined]  # an ApplianceInfo, typed object to keep the import downward


def map_for_config(config: object) -> RegisterMap:
    """The map a config file gives (``fieldsense registers --config``), opening nothing."""
    estimators = {name: (spec.type, estimator_class(spec.type).outputs)
                  for name, spec in config.estimators.items()}  # type: ignore[attr-defined]  # a config.Config, typed object as above
    settings = config.outputs.get("modbus")  # type: ignore[attr-defined]  # as above
    return build_map(estimators, tuple(config.devices), settings)  # type: ignore[attr-defined]  # as above
