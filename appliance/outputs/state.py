"""The published state every output reads: the catalogue of published values, latched faults,
block sequences and the command queue.

The catalogue names what the appliance publishes (system values, each estimator instance's
header and declared outputs, the commands by name) with types, units, ranges and labels; the
Modbus register map places it at addresses, MQTT and OPC UA publish it as named points, so
every protocol shows the same values. ``PublishedState.publish`` (loop thread) runs the
commands queued since the last tick, latches faults and swaps in a new immutable
``Published``; front ends (server threads) read ``state`` and queue commands by name.

Fault latching: a device that has not yet delivered its first sample is *starting* and
latches nothing (nor does the degraded state it causes); from its first sample on, its faults
latch. An overrun latches only when overruns are sustained: more than ``OVERRUN_SHARE`` of the
ticks the loop should run in ``OVERRUN_WINDOW_S``. Every latch and clear is logged with its
reason.
"""

from __future__ import annotations

import binascii
import collections
import enum
import json
import logging
import math
import queue
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from appliance.estimator import CommandSpec, OutputSpec, Result, Status
from appliance.outputs.base import ApplianceInfo
from appliance.snapshot import ApplianceState, Snapshot
from drivers.base import HEALTHY_STATES, DeviceState

log = logging.getLogger("fieldsense.faults")
CATALOGUE_VERSION = 1  # bumped when the rules that name and type the values change
LIMITS = {"int16": (-(2**15), 2**15 - 1), "uint16": (0, 2**16 - 1),
          "int32": (-(2**31), 2**31 - 1), "uint32": (0, 2**32 - 1)}
MAX_DEVICES = 60  # devices whose states the system block publishes
# sustained overruns: a late tick now and then on a shared machine (one a minute at 30 Hz is
# 0.06 % of ticks) is not a fault; 5 % of 10 s of ticks late means the loop cannot hold its
# rate (its measured rate is then 5 % short or more) for longer than an operator would shrug off
OVERRUN_SHARE = 0.05
OVERRUN_WINDOW_S = 10.0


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


FAULT_NAMES = {getattr(FaultBit, n): n.lower().replace("_", " ") for n in vars(FaultBit)
               if n.isupper()}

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
class Value:
    """One published value. ``name`` is block-qualified (``system.heartbeat``); ``key`` says
    where its number comes from (see ``system_values``, ``estimator_values``)."""

    name: str
    dtype: str
    unit: str
    low: float
    high: float
    description: str
    key: str
    labels: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class ValueBlock:
    """The system block or one estimator instance's: its values in published order."""

    name: str
    type: str
    values: tuple[Value, ...]


@dataclass(frozen=True, slots=True)
class CommandDef:
    """One command, reached by ``name``. ``action`` is ``enable``, ``acknowledge`` or the name
    of an estimator command; ``estimator`` is empty for appliance-wide ones."""

    name: str
    low: int
    high: int
    description: str
    action: str
    estimator: str = ""


@dataclass(frozen=True, slots=True)
class Catalogue:
    """Everything published: blocks (system first, then estimators in config order) and the
    commands (acknowledge, then per estimator enable and its declared commands)."""

    blocks: tuple[ValueBlock, ...]
    commands: tuple[CommandDef, ...]
    devices: tuple[str, ...]
    by_name: Mapping[str, CommandDef] = field(default_factory=dict)

    def block(self, name: str) -> ValueBlock:
        return next(b for b in self.blocks if b.name == name)

    def identity(self) -> int:
        """CRC-16/CCITT of the names and types published: changes when any value or command
        is added, removed, renamed or retyped."""
        layout: list[tuple[object, ...]] = [(v.name, v.dtype) for b in self.blocks for v in b.values]
        layout += [(c.name, c.low, c.high) for c in self.commands]
        return binascii.crc_hqx(json.dumps(layout).encode(), 0xFFFF)


def _labels(enum_type: type) -> tuple[str, ...]:
    return tuple(f"{m.value}={m.name.lower()}" for m in enum_type)  # type: ignore[attr-defined]


# system block: (name, dtype, unit, low, high, description, key, labels)
SYSTEM_VALUES: tuple[tuple[str, str, str, float, float, str, str, tuple[str, ...]], ...] = (
    ("map_version", "uint16", "", 0, 65535, "layout rules version (this document)", "map_version", ()),
    ("heartbeat", "uint16", "", 0, 65535, "loop ticks executed, wraps at 65536", "heartbeat", ()),
    ("appliance_state", "uint16", "", 0, 3, "appliance state", "state", _labels(ApplianceState)),
    ("fault_flags", "uint16", "", 0, 1023, "latched faults since the last acknowledge: "
     "1 estimator error, 2 sustained loop overruns (over 5 % of the ticks of 10 s), 4 device "
     "not OK, 8 degraded, 16 clock step, 32 output write error or lines dropped, "
     "64 Modbus client throttled, 128 malformed Modbus frame, 256 serial line noise, "
     "512 device reconnected; a device that has not yet delivered its first sample is "
     "starting and latches nothing", "faults", ()),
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


def system_block(devices: Sequence[str]) -> ValueBlock:
    values = [Value(f"system.{name}", dtype, unit, low, high, text, key, labels)
              for name, dtype, unit, low, high, text, key, labels in SYSTEM_VALUES]
    values += [Value(f"system.device.{device}.state", "uint16", "", 0, 6,
                     f"state of device {device}", f"device:{index}", _labels(DeviceState))
               for index, device in enumerate(devices)]
    return ValueBlock("system", "system", tuple(values))


def estimator_block(name: str, type_name: str, outputs: Sequence[OutputSpec]) -> ValueBlock:
    values = [Value(f"{name}.{field_name}", dtype, unit, low, high, text, key, labels)
              for field_name, dtype, unit, low, high, text, key, labels in HEADER]
    values += [Value(f"{name}.{spec.name}", spec.dtype, spec.unit, spec.low, spec.high,
                     spec.description, f"value:{spec.name}",
                     tuple(f"{i}={label}" for i, label in enumerate(spec.labels)))
               for spec in outputs]
    return ValueBlock(name, type_name, tuple(values))


def build_catalogue(estimators: Mapping[str, tuple[str, tuple[OutputSpec, ...]]],
                    devices: Sequence[str],
                    commands: Mapping[str, tuple[CommandSpec, ...]] | None = None) -> Catalogue:
    """The catalogue for these estimator instances (name -> (type, outputs)) and devices, in
    order. ``commands``: each instance's declared commands (default: from its class)."""
    from appliance.estimator import estimator_class

    if commands is None:
        commands = {name: estimator_class(type_name).commands
                    for name, (type_name, _) in estimators.items()}
    blocks = [system_block(devices)]
    blocks += [estimator_block(name, type_name, outputs)
               for name, (type_name, outputs) in estimators.items()]
    defs = [CommandDef("command.acknowledge_faults", 1, 1, "write 1: clear the latched "
                       "fault_flags (faults still present stay set)", "acknowledge"),
            CommandDef("command.record", 0, 65535, "write N: record the next N seconds of the "
                       "devices and results into the state directory (a recording under way "
                       "then ends N s from now; N up to [record] max_seconds, else failed), "
                       "0: stop; reads the seconds left", "record")]
    for name in estimators:
        defs.append(CommandDef(f"{name}.enable", 0, 1, f"1: run {name}, 0: stop it (its block "
                               "then reads status disabled); reads the current state",
                               "enable", name))
        defs += [CommandDef(f"{name}.{spec.name}", spec.low, spec.high, spec.description,
                            spec.name, name) for spec in commands.get(name, ())]
    return Catalogue(tuple(blocks), tuple(defs), tuple(devices), {c.name: c for c in defs})


@dataclass(frozen=True, slots=True)
class Published:
    """One tick as published: its snapshot, each block's sequence (heartbeat when its result
    last changed), latched faults, the outcome of the last command."""

    snapshot: Snapshot | None
    sequences: Mapping[str, int] = field(default_factory=dict)
    faults: int = 0
    command_result: int = CommandResult.NONE
    commands_done: int = 0
    last_command: str = ""  # name of the last command executed


def system_values(snapshot: Snapshot, devices: int, estimators: int, map_id: int,
                  faults: int = 0, rejected: int = 0) -> dict[str, float | int]:
    """Value key -> number of the system block for ``snapshot``; ``map_id`` is the identity
    of what the front end shows (the register layout, or the catalogue)."""
    system = snapshot.system
    values: dict[str, float | int] = {
        "map_version": CATALOGUE_VERSION, "map_id": map_id, "heartbeat": system.ticks_run & 0xFFFF,
        "state": int(system.state), "faults": faults, "device_count": devices,
        "estimator_count": estimators, "zero": 0,
        "uptime": int(system.uptime_s), "wall": int(snapshot.wall), "rate": system.rate_hz,
        "target_rate": system.target_rate_hz, "worst": system.worst_tick_ms,
        "p99": system.p99_tick_ms, "overruns": system.overruns,
        "skipped": system.skipped_ticks, "estimator_errors": system.estimator_errors,
        "rejected": rejected,
    }
    counters = {"device_reconnects": sum(d.reconnects for d in system.devices), **system.counters}
    for name, value in counters.items():
        values[f"counter:{name}"] = value
    for index, device in enumerate(system.devices[:devices]):
        values[f"device:{index}"] = int(device.state)
    return values


def estimator_values(result: Result | None, sequence: int) -> dict[str, float | int]:
    """Value key -> number of an estimator block showing ``result``, published at heartbeat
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


class Refusal(enum.Enum):
    """Why a command was not queued (each front end answers in its protocol's terms)."""

    UNKNOWN = "no such command"
    OUT_OF_RANGE = "value out of range"


def fault_names(bits: int) -> str:
    return ", ".join(name for bit, name in sorted(FAULT_NAMES.items()) if bits & bit) or "none"


class FaultWatch:
    """Which faults are present in a tick, with a reason for each (see the module docstring)."""

    def __init__(self) -> None:
        self.previous: Snapshot | None = None
        self.up: set[str] = set()  # devices that have delivered a sample
        self.overruns: collections.deque[tuple[float, int]] = collections.deque()

    def present(self, snapshot: Snapshot) -> dict[int, str]:
        system, previous = snapshot.system, self.previous
        for device in system.devices:
            if device.samples > 0 and device.name not in self.up:
                self.up.add(device.name)
                log.info("device %s delivered its first sample: its faults latch from now on%s",
                         device.name, "; every device is up" if len(self.up) == len(system.devices)
                         else "")
        faults: dict[int, str] = {}
        if previous is not None:
            if system.estimator_errors > previous.system.estimator_errors:
                faults[FaultBit.ESTIMATOR_ERROR] = "an estimator step raised"
            reconnected = [d.name for d, p in zip(system.devices, previous.system.devices, strict=False)
                           if d.name in self.up and d.reconnects > p.reconnects]
            if reconnected:
                faults[FaultBit.DEVICE_RECONNECT] = f"reopened: {', '.join(reconnected)}"
            for name, bit in COUNTER_FAULTS.items():
                if system.counters.get(name, 0) > previous.system.counters.get(name, 0):
                    faults[bit] = f"counter {name} grew"
        overrun = self._sustained_overrun(snapshot)
        if overrun:
            faults[FaultBit.OVERRUN] = overrun
        down = [f"{d.name} {d.state.name.lower()}" for d in system.devices
                if d.name in self.up and d.state not in HEALTHY_STATES]
        if down:
            faults[FaultBit.DEVICE_NOT_OK] = ", ".join(down)
        if system.state == ApplianceState.DEGRADED:
            errors = [e.name for e in system.estimators if e.status == Status.ERROR]
            if down or errors:
                faults[FaultBit.DEGRADED] = ", ".join(down + [f"estimator {e} error" for e in errors])
        self.previous = snapshot
        return faults

    def _sustained_overrun(self, snapshot: Snapshot) -> str:
        system = snapshot.system
        now, window = system.uptime_s, self.overruns
        window.append((now, system.overruns))
        while window and window[0][0] < now - OVERRUN_WINDOW_S:
            window.popleft()
        late = system.overruns - window[0][1]
        ticks = max(1.0, system.target_rate_hz * OVERRUN_WINDOW_S)
        if late > OVERRUN_SHARE * ticks:
            return (f"{late} ticks late in the last {OVERRUN_WINDOW_S:.0f} s, over "
                    f"{OVERRUN_SHARE:.0%} of its {ticks:.0f} ticks")
        return ""


class PublishedState:
    """Latched faults, sequences and commands for every front end (see the module docstring).
    ``command(action, estimator, value)`` runs a command in the loop thread."""

    def __init__(self, catalogue: Catalogue,
                 command: Callable[[str, str, int], None] | None = None) -> None:
        self.catalogue = catalogue
        self.map_id = catalogue.identity()
        self._command = command
        self._queue: queue.SimpleQueue[list[tuple[CommandDef, int]]] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._accepted = 0  # commands queued (server threads, under the lock)
        self._state = Published(None)
        self._latest: dict[str, Result] = {}
        self._watch = FaultWatch()

    @property
    def state(self) -> Published:
        return self._state

    # ---- server threads
    def refusal(self, name: str, value: int) -> Refusal | None:
        """Why ``name = value`` would be refused, or None."""
        command = self.catalogue.by_name.get(name)
        if command is None:
            return Refusal.UNKNOWN
        if not command.low <= value <= command.high:
            log.warning("command %s=%d refused: allowed %d..%d", name, value, command.low,
                        command.high)
            return Refusal.OUT_OF_RANGE
        return None

    def submit(self, batch: Sequence[tuple[str, int]]) -> Refusal | None:
        """Queue commands (name, value) to run at the next tick, all or none."""
        for name, value in batch:
            refused = self.refusal(name, value)
            if refused is not None:
                return refused
        with self._lock:
            self._accepted += len(batch)
        self._queue.put([(self.catalogue.by_name[name], value) for name, value in batch])
        return None

    def pending(self) -> bool:
        return self._accepted > self._state.commands_done

    # ---- loop thread
    def publish(self, snapshot: Snapshot) -> None:
        state = self._state
        result, done, last = state.command_result, state.commands_done, state.last_command
        present = self._watch.present(snapshot)
        faults = self._latch(state.faults, present)
        while True:
            try:
                batch = self._queue.get_nowait()
            except queue.Empty:
                break
            for command, value in batch:
                ok = self._execute(command, value)
                if command.action == "acknowledge" and ok:
                    faults = self._acknowledge(faults, present)
                result = CommandResult.DONE if ok else CommandResult.FAILED
                done, last = done + 1, command.name
        sequences = state.sequences
        changed = {name: snapshot.system.ticks_run & 0xFFFF for name, r in snapshot.latest.items()
                   if self._latest.get(name) is not r}
        if changed:
            sequences = {**sequences, **changed}
            self._latest = dict(snapshot.latest)
        self._state = Published(snapshot, sequences, faults, result, done, last)

    @staticmethod
    def _latch(latched: int, present: Mapping[int, str]) -> int:
        for bit, reason in present.items():
            if not latched & bit:
                log.warning("fault latched: %s (%s)", FAULT_NAMES[bit], reason)
                latched |= bit
        return latched

    @staticmethod
    def _acknowledge(latched: int, present: Mapping[int, str]) -> int:
        kept = sum(present)
        log.info("faults acknowledged: cleared %s; still present: %s",
                 fault_names(latched & ~kept), fault_names(kept))
        return kept

    def _execute(self, command: CommandDef, value: int) -> bool:
        if command.action == "acknowledge":
            return True
        if self._command is None:
            log.error("command %s=%d: this appliance takes no commands", command.name, value)
            return False
        try:
            self._command(command.action, command.estimator, value)
        except Exception as exc:  # an estimator's command code must not break the front ends
            log.error("command %s=%d failed: %s", command.name, value, exc)
            return False
        log.info("command %s=%d done", command.name, value)
        return True


def state_for(info: ApplianceInfo) -> tuple[PublishedState, bool]:
    """The appliance's published state, or (an output built alone, as in tests and benches)
    a new one; True when it is new and the output must publish into it itself."""
    if info.state is not None:
        return info.state, False
    return PublishedState(build_catalogue(info.estimators, info.devices), info.command), True
