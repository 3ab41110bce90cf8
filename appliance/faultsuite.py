"""The fault-injection suite: the field's faults, one after another during ONE run of the
appliance on the simulated clock, each detected, reported in the status registers and the log,
and recovered from without a restart, with nothing already published or saved lost.

The run is scripted from a tick hook (the loop thread): before each fault the suite waits until
every device is OK and acknowledges the latched ``fault_flags`` through the real Modbus TCP server;
then it injects the fault and, every tick, reads the system block with a real pymodbus client,
decodes it with the register map and checks that fault's detection and recovery conditions.
Times are simulated seconds after the injection. Parts that run on real time (sockets, the pty of
the FASTRAK emulator, the JSON-lines writer thread) are kept in proportion by pacing simulated
time to at most ``speed`` times real time.

    records = run_faults()                 # the light CI site (LIGHT_SITE)
    records = run_faults(config_module.load("site.toml"), workdir)

The suite adapts the config it is given: the JSON-lines output goes to ``<workdir>/faults.jsonl``
(a symlink the disk-full fault repoints at ``/dev/full``), the Modbus TCP server listens on a free
port and command writes are allowed (to acknowledge faults).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from appliance import config as config_module
from appliance.clock import SimClock
from appliance.config import Config
from appliance.daemon import Appliance
from appliance.estimator import Status
from appliance.outputs.jsonl import JsonlConfig, JsonlOutput
from appliance.status import Snapshot
from drivers.base import DeviceState
from drivers.samples import DeviceKind
from firmware_bridge.config import ModbusConfig, ModbusTcpConfig
from firmware_bridge.encode import decode_block
from firmware_bridge.regmap import FaultBit
from firmware_bridge.servers import ModbusTcpOutput
from simulator.faults import ModbusFlood, malformed_frames, send_malformed

log = logging.getLogger("fieldsense.faultsuite")

LIGHT_SITE = """
[loop]
rate_hz = 30
[devices.camera]
url = "sim://testcard?seed=1"
stall_timeout_s = 1.0
retry_initial_s = 0.25
retry_max_s = 1.0
[devices.stereo]
url = "sim://testcard-stereo?seed=2"
stall_timeout_s = 1.0
[devices.tracker]
url = "sim://tracker?seed=3"
stall_timeout_s = 1.0
retry_initial_s = 0.25
retry_max_s = 1.0
[estimators.scene_stats]
camera = "camera"
rate_hz = 10
[estimators.gesture]
tracker = "tracker"
rate_hz = 30
[outputs.modbus_tcp]
port = 0
[outputs.jsonl]
path = "faults.jsonl"
"""
JSONL_NAME = "faults.jsonl"


class Step:
    """One fault: ``inject``, then ``detected`` and ``recovered`` are asked every tick; each
    returns "" while not yet, else the register evidence. ``lasts_s``: how long the fault itself
    lasts (simulated seconds; the suite undoes it after that when it must)."""

    name = ""
    lasts_s = 0.0
    log_words: tuple[str, ...] = ()  # log lines naming what this fault touches

    def inject(self, run: FaultRun) -> None:
        raise NotImplementedError

    def undo(self, run: FaultRun) -> None:
        """End the fault ``lasts_s`` after injection (faults that end by themselves: nothing)."""

    def detected(self, run: FaultRun) -> str:
        raise NotImplementedError

    def recovered(self, run: FaultRun) -> str:
        raise NotImplementedError


class DeviceFault(Step):
    """A simulated device fault: ``disconnect``, ``stall`` or ``garbage`` (``inject`` on the
    device itself, timed on the simulated clock)."""

    def __init__(self, name: str, device: str, kind: str, lasts_s: float,
                 bad_states: tuple[DeviceState, ...]) -> None:
        self.name, self.device, self.kind, self.lasts_s = name, device, kind, lasts_s
        self.bad_states = bad_states
        self.log_words = (f"device {device}",)

    def inject(self, run: FaultRun) -> None:
        self.reconnects = run.register("device_reconnects")
        self.samples = run.device_status(self.device).samples
        run.appliance.devices[self.device].inject(self.kind, self.lasts_s)  # type: ignore[attr-defined]

    def detected(self, run: FaultRun) -> str:
        state = run.register(f"device.{self.device}.state")
        if state in self.bad_states and run.flags() & FaultBit.DEVICE_NOT_OK:
            return (f"system.device.{self.device}.state={state} ({DeviceState(state).name.lower()}), "
                    f"fault_flags bit {FaultBit.DEVICE_NOT_OK} (device not OK)")
        return ""

    def recovered(self, run: FaultRun) -> str:
        state = run.register(f"device.{self.device}.state")
        status = run.device_status(self.device)
        if state != DeviceState.OK or status.samples <= self.samples or run.since_injection() < self.lasts_s:
            return ""
        fresh = run.fresh_results(self.device)
        if fresh is None:
            return ""
        reconnects = run.register("device_reconnects") - self.reconnects
        if self.kind == "disconnect" and not reconnects:
            return ""
        return (f"system.device.{self.device}.state=2 (ok), device_reconnects +{reconnects}, "
                f"{status.samples - self.samples} new samples{fresh}")


class LineNoise(DeviceFault):
    """Garbage bytes on the tracker's serial line: the driver's framer must resync."""

    def __init__(self, device: str, lasts_s: float) -> None:
        super().__init__("tracker garbage on the line", device, "garbage", lasts_s, ())
        self.log_words = (f"device {device}",)

    def inject(self, run: FaultRun) -> None:
        self.skipped = run.register("serial_skipped_bytes")
        self.quiet_since: float | None = None
        super().inject(run)

    def detected(self, run: FaultRun) -> str:
        grown = run.register("serial_skipped_bytes") - self.skipped
        if grown > 0 and run.flags() & FaultBit.LINE_NOISE:
            return f"serial_skipped_bytes +{grown}, fault_flags bit {FaultBit.LINE_NOISE} (line noise)"
        return ""

    def recovered(self, run: FaultRun) -> str:
        skipped = run.register("serial_skipped_bytes")
        if run.since_injection() < self.lasts_s or skipped != self.last_seen(skipped, run):
            return ""
        if run.now() - (self.quiet_since or run.now()) < 1.2:  # the driver says "clean" after 1 s
            return ""
        evidence = super().recovered(run)
        if not evidence:
            return ""
        return f"serial_skipped_bytes steady at +{skipped - self.skipped} for 1.2 s, {evidence}"

    def last_seen(self, skipped: int, run: FaultRun) -> int:
        """The count of the previous tick; restarts the quiet timer when it moved."""
        previous = getattr(self, "_previous", None)
        self._previous = skipped
        if previous != skipped:
            self.quiet_since = run.now()
        return skipped


class ModbusFloodStep(Step):
    """A Modbus TCP client sending requests as fast as it can; the suite's own client (the
    "other client") goes on reading every tick and must be served throughout."""

    name = "modbus client floods requests"
    log_words = ("request rate", "requests throttled")

    def __init__(self, seconds: float) -> None:
        self.lasts_s = seconds

    def inject(self, run: FaultRun) -> None:
        self.throttled = run.register("modbus_throttled")
        run.reset_client_figures()
        host, port = run.server.address  # type: ignore[misc]
        self.flood = ModbusFlood(host, port, run.unit, self.lasts_s).start()
        run.helpers.append(self.flood)

    def detected(self, run: FaultRun) -> str:
        grown = run.register("modbus_throttled") - self.throttled
        if grown > 0 and run.flags() & FaultBit.MODBUS_THROTTLED:
            return f"modbus_throttled +{grown}, fault_flags bit {FaultBit.MODBUS_THROTTLED}"
        return ""

    def recovered(self, run: FaultRun) -> str:
        """Over once the flooder stopped and nothing was throttled for 1.2 s (the gate logs the
        end of a flood after 1 s)."""
        grown = run.register("modbus_throttled") - self.throttled
        if grown != getattr(self, "_last", None):
            self._last, self._steady_since = grown, run.now()
        if not self.flood.done() or run.client_failures or run.now() - self._steady_since < 1.2:
            return ""
        rate = self.flood.replies / max(self.flood.elapsed_s, 1e-9)
        return (f"flood over: {self.flood.replies} replies to the flooder in {self.flood.elapsed_s:.1f} s "
                f"({rate:.0f}/s, limit {run.server.gate.max_requests_per_s:g}/s), {grown} requests "
                f"throttled; the other client: {run.client_reads} reads, 0 failed, slowest "
                f"{run.client_worst_s * 1e3:.0f} ms")


class MalformedStep(Step):
    """A client sending malformed frames (bad MBAP protocol id and length, unknown function,
    truncated), each on its own connection."""

    name = "modbus client sends malformed frames"
    log_words = ("malformed",)

    def inject(self, run: FaultRun) -> None:
        self.malformed = run.register("modbus_malformed")
        self.expected = {name: want for name, (_, want) in malformed_frames(run.unit).items()}
        self.outcomes: dict[str, str] = {}
        run.reset_client_figures()
        host, port = run.server.address  # type: ignore[misc]

        def send() -> None:
            self.outcomes = send_malformed(host, port, run.unit)

        self.thread = threading.Thread(target=send, name="fault-modbus-malformed", daemon=True)
        self.thread.start()
        run.helpers.append(self.thread)

    def detected(self, run: FaultRun) -> str:
        grown = run.register("modbus_malformed") - self.malformed
        if grown > 0 and run.flags() & FaultBit.MODBUS_MALFORMED:
            return f"modbus_malformed +{grown}, fault_flags bit {FaultBit.MODBUS_MALFORMED}"
        return ""

    def recovered(self, run: FaultRun) -> str:
        grown = run.register("modbus_malformed") - self.malformed
        if self.thread.is_alive() or grown < len(self.expected) or run.client_failures:
            return ""
        if self.outcomes != self.expected:
            self.problem = f"outcomes {self.outcomes}, expected {self.expected}"
            return ""
        text = ", ".join(f"{name}: {how}" for name, how in self.outcomes.items())
        return (f"modbus_malformed +{grown} ({text}); the other client: {run.client_reads} reads "
                f"meanwhile, 0 failed")


class DiskFull(Step):
    """The JSON-lines disk fills up: its path (a symlink) points at ``/dev/full`` for
    ``lasts_s``, then back at the real file."""

    name = "JSON-lines disk full"
    log_words = ("jsonl",)

    def __init__(self, seconds: float) -> None:
        self.lasts_s = seconds

    def inject(self, run: FaultRun) -> None:
        self.errors = run.register("output_write_errors")
        self.written = run.jsonl.written
        self.max_held = 0
        _point(run.jsonl_link, "/dev/full")

    def undo(self, run: FaultRun) -> None:
        _point(run.jsonl_link, run.jsonl_file)

    def detected(self, run: FaultRun) -> str:
        errors = run.register("output_write_errors") - self.errors
        held = run.register("output_lines_held")
        self.max_held = max(self.max_held, held)
        if errors > 0 and held > 0 and run.flags() & FaultBit.OUTPUT_ERROR:
            return (f"output_write_errors +{errors}, output_lines_held={held}, fault_flags bit "
                    f"{FaultBit.OUTPUT_ERROR}")
        return ""

    def recovered(self, run: FaultRun) -> str:
        held = run.register("output_lines_held")
        self.max_held = max(self.max_held, held)
        if run.since_injection() < self.lasts_s or held > 0 or run.jsonl.written <= self.written:
            return ""
        dropped = run.register("output_lines_dropped")
        return (f"output_lines_held=0 (at most {self.max_held} held), output_lines_dropped={dropped}, "
                f"{run.jsonl.written - self.written} lines written since the fault began")


class ClockStep(Step):
    """The wall clock steps (NTP) by ``seconds``; the loop must keep its monotonic schedule."""

    name = "clock step (NTP)"
    log_words = ("clock",)

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds

    def inject(self, run: FaultRun) -> None:
        self.steps = run.register("clock_steps")
        self.tick = run.snapshot.system.tick
        self.skipped = run.snapshot.system.skipped_ticks
        run.clock.step_wall(self.seconds)

    def detected(self, run: FaultRun) -> str:
        grown = run.register("clock_steps") - self.steps
        if grown > 0 and run.flags() & FaultBit.CLOCK_STEP:
            return f"clock_steps +{grown}, fault_flags bit {FaultBit.CLOCK_STEP} (clock step)"
        return ""

    def recovered(self, run: FaultRun) -> str:
        system = run.snapshot.system
        ticks = system.tick - self.tick
        expected = round(run.since_injection() * system.target_rate_hz)
        wall_error = abs(run.register("wall_time") - run.clock.wall())
        if ticks < system.target_rate_hz or abs(ticks - expected) > 1 or wall_error > 1.5:
            return ""
        return (f"{ticks} ticks in {run.since_injection():.2f} s on the monotonic clock "
                f"(skipped +{system.skipped_ticks - self.skipped}); wall_time follows the new "
                f"clock ({self.seconds:+.0f} s)")


def _point(link: Path, target: str | Path) -> None:
    """Repoint a symlink in one rename."""
    tmp = link.with_name(link.name + ".new")
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    os.symlink(str(target), tmp)
    os.replace(tmp, link)


def default_steps(appliance: Appliance) -> list[Step]:
    """The scripted faults for this appliance's devices (first camera, stereo rig, tracker)."""
    def first(kind: DeviceKind) -> str | None:
        return next((n for n, d in appliance.devices.items() if d.kind == kind and hasattr(d, "inject")),
                    None)

    camera, stereo, tracker = first(DeviceKind.CAMERA), first(DeviceKind.STEREO), first(DeviceKind.TRACKER)
    not_ok = (DeviceState.RECONNECTING, DeviceState.FAILED)
    steps: list[Step] = []
    if camera:
        steps.append(DeviceFault("camera disappears and returns", camera, "disconnect", 2.0, not_ok))
    if tracker:
        steps.append(DeviceFault("tracker cable pulled", tracker, "disconnect", 2.0, not_ok))
        steps.append(LineNoise(tracker, 2.0))
    if stereo:
        steps.append(DeviceFault("stereo rig stalls", stereo, "stall", 3.0, (DeviceState.STALLED,)))
    steps += [ModbusFloodStep(2.0), MalformedStep(), DiskFull(2.0), ClockStep(-45.0)]
    return steps


def adapt(config: Config, workdir: Path) -> Config:
    """The config with the suite's JSON-lines path, a free Modbus TCP port and writes on."""
    outputs = dict(config.outputs)
    jsonl = outputs.get("jsonl") or JsonlConfig()
    outputs["jsonl"] = dataclasses.replace(jsonl, path=str(workdir / JSONL_NAME))
    tcp = outputs.get("modbus_tcp") or ModbusTcpConfig()
    outputs["modbus_tcp"] = dataclasses.replace(tcp, port=0, bind="127.0.0.1")
    outputs["modbus"] = dataclasses.replace(outputs.get("modbus") or ModbusConfig(), allow_writes=True)
    return dataclasses.replace(config, outputs=outputs)


class _Capture(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.lines: list[tuple[float, str]] = []
        self.clock: SimClock | None = None

    def emit(self, record: logging.LogRecord) -> None:
        stamp = self.clock.now() if self.clock is not None else 0.0
        self.lines.append((stamp, f"{record.levelname} {record.name}: {record.getMessage()}"))


class FaultRun:
    """One scripted run. ``run()`` returns the records (see ``run_faults``); ``published`` holds
    (tick, estimator) of every result the loop published to the JSON-lines output."""

    def __init__(self, config: Config | None = None, workdir: str | Path | None = None, *,
                 speed: float = 1.0, steps: Callable[[Appliance], list[Step]] = default_steps,
                 settle_s: float = 0.5, detect_timeout_s: float = 10.0,
                 recover_timeout_s: float = 20.0, warmup_timeout_s: float = 30.0) -> None:
        self.config = config or config_module.loads(LIGHT_SITE, source="faultsuite LIGHT_SITE")
        self.workdir = Path(workdir) if workdir is not None else None
        self.speed = speed
        self.make_steps = steps
        self.settle_s, self.warmup_timeout_s = settle_s, warmup_timeout_s
        self.detect_timeout_s, self.recover_timeout_s = detect_timeout_s, recover_timeout_s
        self.records: list[dict[str, Any]] = []
        self.published: list[tuple[int, str]] = []
        self.helpers: list[Any] = []
        self.values: dict[str, float | int] = {}
        self.client_reads = self.client_failures = 0
        self.client_worst_s = 0.0
        self.error: BaseException | None = None

    # ---- what steps use
    def now(self) -> float:
        return self.clock.now()

    def since_injection(self) -> float:
        return self.clock.now() - self.injected_at

    def register(self, name: str) -> int:
        return int(self.values.get(f"system.{name}", 0))

    def flags(self) -> int:
        return self.register("fault_flags")

    def device_status(self, name: str) -> Any:
        return next(d for d in self.snapshot.system.devices if d.name == name)

    def fresh_results(self, device: str) -> str | None:
        """", <estimators> valid again" once every estimator reading ``device`` has published a
        valid result on data from after the fault ended; None before; "" when none reads it."""
        wired = [name for name, spec in self.config.estimators.items()
                 if device in spec.devices.values() and spec.enabled]
        if not wired:
            return ""
        since = self.injected_wall + self.step.lasts_s
        if all(self.last_valid.get(name, -1.0) >= since for name in wired):
            return f", {', '.join(wired)} valid again on fresh data"
        return None

    def reset_client_figures(self) -> None:
        self.client_reads = self.client_failures = 0
        self.client_worst_s = 0.0

    # ---- the run
    def run(self) -> list[dict[str, Any]]:
        if self.workdir is None:
            with tempfile.TemporaryDirectory(prefix="fieldsense-faults-") as tmp:
                self.workdir = Path(tmp)
                return self._run()
        return self._run()

    def _run(self) -> list[dict[str, Any]]:
        assert self.workdir is not None
        self.jsonl_file = self.workdir / "faults.data.jsonl"
        self.jsonl_link = self.workdir / JSONL_NAME
        self.jsonl_file.touch()
        _point(self.jsonl_link, self.jsonl_file)
        config = adapt(self.config, self.workdir)
        self.clock = SimClock()
        capture = _Capture()
        capture.clock = self.clock
        logger = logging.getLogger("fieldsense")
        old_level = logger.level
        logger.setLevel(min(logging.INFO, old_level or logging.INFO))
        logger.addHandler(capture)
        self.log_lines = capture.lines
        try:
            self.appliance = Appliance(config, clock=self.clock, tick_hooks=[self._on_tick])
            # this thread runs the loop: own the clock before devices start, so no reader
            # thread moves simulated time while the suite connects its client
            self.clock.owner = threading.get_ident()
            with self.appliance:
                self._connect()
                try:
                    self.appliance.run(duration=3600.0)
                finally:
                    self.client.close()
                    self._join_helpers()
        finally:
            logger.removeHandler(capture)
            logger.setLevel(old_level)
        if self.error is not None:
            raise self.error
        self._collect_log()
        self.records.append(self._integrity())
        return self.records

    def _connect(self) -> None:
        from pymodbus.client import ModbusTcpClient

        self.server = next(o for o in self.appliance.outputs if isinstance(o, ModbusTcpOutput))
        self.jsonl = next(o for o in self.appliance.outputs if isinstance(o, JsonlOutput))
        deadline = time.monotonic() + 10.0
        while self.server.address is None and time.monotonic() < deadline:
            time.sleep(0.02)
        host, port = self.server.address or ("127.0.0.1", 0)
        self.unit = max(1, self.server.config.unit_id)
        self.map = self.server.bridge.map
        self.system = self.map.block("system")
        self.ack_address = next(c.address for c in self.map.commands if c.action == "acknowledge")
        self.client = ModbusTcpClient(host, port=port, timeout=2.0, retries=0)
        self.client.connect()
        self.steps = self.make_steps(self.appliance)
        self.filter = self.jsonl.config.estimators
        self.last_valid: dict[str, float] = {}
        self.phase, self.phase_at, self.index = "warmup", 0.0, 0
        self.real_start: float | None = None

    def _join_helpers(self) -> None:
        for helper in self.helpers:
            helper.join()

    def _on_tick(self, snapshot: Snapshot) -> None:
        try:
            self.snapshot = snapshot
            self._pace()
            for name, result in snapshot.published.items():
                if not self.filter or name in self.filter:
                    self.published.append((snapshot.tick, name))
                if result.status == Status.VALID and result.data_time is not None:
                    self.last_valid[name] = result.data_time
            self._read_registers()
            self._advance()
        except BaseException as exc:  # the loop would only log it: stop the run and raise it
            self.error = exc
            self.appliance.stop()

    def _pace(self) -> None:
        """Keep simulated time at most ``speed`` times real time."""
        now = time.monotonic()
        if self.real_start is None:
            self.real_start, self.sim_start = now, self.clock.now()
        ahead = self.real_start + (self.clock.now() - self.sim_start) / self.speed - now
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < -0.1:  # fell behind (a slow tick): never catch up faster than ``speed``
            self.real_start -= ahead

    def _read_registers(self) -> None:
        from pymodbus.exceptions import ModbusException

        began = time.monotonic()
        try:
            reply = self.client.read_input_registers(0, count=self.system.size, device_id=self.unit)
            failed = reply.isError()
        except ModbusException:
            failed = True
        if failed:
            self.client_failures += 1
            self.client.connect()
            return
        self.client_reads += 1
        self.client_worst_s = max(self.client_worst_s, time.monotonic() - began)
        self.values = decode_block(self.system, reply.registers, self.map.word_order)

    def _acknowledge(self) -> None:
        from pymodbus.exceptions import ModbusException

        try:
            self.client.write_register(self.ack_address, 1, device_id=self.unit)
        except ModbusException as exc:
            log.warning("fault suite: acknowledge failed: %s", exc)

    def _all_ok(self) -> bool:
        return all(d.state == DeviceState.OK for d in self.snapshot.system.devices)

    def _enter(self, phase: str) -> None:
        self.phase, self.phase_at = phase, self.clock.now()

    def _advance(self) -> None:
        now, waited = self.clock.now(), self.clock.now() - self.phase_at
        if self.phase == "warmup":
            if (self._all_ok() and self.jsonl.written > 0) or waited > self.warmup_timeout_s:
                self._enter("settle")
        elif self.phase == "settle":
            if self.index >= len(self.steps):
                self.blocks_check = self._check_blocks()
                self.appliance.stop()
            elif waited >= self.settle_s and (self._all_ok() or waited > self.warmup_timeout_s):
                self._acknowledge()
                self._enter("clean")
        elif self.phase == "clean":
            if self.flags() == 0 or waited > 5.0:
                self._inject(now)
            elif int(waited * 30) % 15 == 0:
                self._acknowledge()
        elif self.phase in ("detect", "recover"):
            self._watch(now)

    def _inject(self, now: float) -> None:
        self._collect_log()
        self.step = self.steps[self.index]
        self.flags_before = self.flags()
        self.injected_at, self.injected_wall = now, self.clock.wall()
        self.injected_tick = self.snapshot.tick
        self.undone = False
        self.detection = self.recovery = ""
        self.detected_at: float | None = None
        self.log_from = len(self.log_lines)
        log.info("fault suite: injecting %r", self.step.name)
        self.step.inject(self)
        self._enter("detect")

    def _watch(self, now: float) -> None:
        step = self.step
        if not self.undone and self.since_injection() >= step.lasts_s:
            step.undo(self)
            self.undone = True
        if self.phase == "detect":
            self.detection = step.detected(self)
            if self.detection:
                self.detected_at = now
                self._enter("recover")
            elif self.since_injection() > self.detect_timeout_s:
                self._finish(ok=False)
            return
        self.recovery = step.recovered(self)
        if self.recovery:
            self._finish(ok=True)
        elif self.since_injection() > self.recover_timeout_s + step.lasts_s:
            self._finish(ok=False)

    def _collect_log(self) -> None:
        """The log lines of the fault that ended, up to the next injection: it is ok only when
        the log told of it."""
        record, self.open_record = getattr(self, "open_record", None), None
        if record is None:
            return
        words = self.step.log_words
        record["log"] = [text for _, text in self.log_lines[self.log_from:]
                         if any(word in text for word in words) and log.name not in text][:8]
        record["ok"] = record["ok"] and bool(record["log"])

    def _finish(self, ok: bool) -> None:
        step = self.step
        if not self.undone:
            step.undo(self)
            self.undone = True
        record = {
            "fault": step.name,
            "injected_at_s": round(self.injected_at, 3),
            "lasts_s": step.lasts_s,
            "detected_after_s": None if self.detected_at is None
            else round(self.detected_at - self.injected_at, 3),
            "recovered_after_s": round(self.clock.now() - self.injected_at, 3) if ok else None,
            "how_detected": self.detection or "not detected",
            "register_evidence": {"fault_flags_before": self.flags_before,
                                  "detected": self.detection,
                                  "recovered": self.recovery or getattr(step, "problem", "not recovered")},
            "log": [],  # filled by _collect_log when the next fault begins
            "published_before": sum(1 for tick, _ in self.published if tick < self.injected_tick),
            "ok": bool(ok and self.detection),
        }
        self.records.append(record)
        self.open_record = record
        level = logging.INFO if record["ok"] else logging.ERROR
        log.log(level, "fault suite: %r %s (detected after %s s, recovered after %s s)", step.name,
                "ok" if record["ok"] else "FAILED", record["detected_after_s"], record["recovered_after_s"])
        self.index += 1
        self._enter("settle")

    def _check_blocks(self) -> tuple[bool, str]:
        """Every estimator block, read through Modbus at the end, holds the latest result the
        loop published for it (status and data time): none was lost or reset by a fault."""
        from pymodbus.exceptions import ModbusException

        problems, checked = [], 0
        for block in self.map.blocks[1:]:
            result = self.snapshot.latest.get(block.name)
            try:
                reply = self.client.read_input_registers(block.base, count=block.size,
                                                         device_id=self.unit)
            except ModbusException as exc:
                problems.append(f"{block.name}: read failed ({exc})")
                continue
            if reply.isError():
                problems.append(f"{block.name}: read refused ({reply})")
                continue
            values = decode_block(block, reply.registers, self.map.word_order)
            status = values[f"{block.name}.status"]
            if result is None:
                problems.append(f"{block.name}: never published")
                continue
            checked += 1
            if status != int(result.status):
                problems.append(f"{block.name}: status {status}, published {int(result.status)}")
            elif result.data_time is not None and \
                    values[f"{block.name}.data_time"] != int(result.data_time // 1):
                problems.append(f"{block.name}: data_time {values[f'{block.name}.data_time']}, "
                                f"published {result.data_time:.3f}")
        return not problems, f"{checked} estimator blocks match the latest results" + \
            (f"; {'; '.join(problems)}" if problems else "")

    def _integrity(self) -> dict[str, Any]:
        """Every published result is in the JSON-lines file once, every line whole; the estimator
        blocks hold the latest results."""
        data = self.jsonl_file.read_bytes()
        lines = data.split(b"\n")
        torn = lines[-1] != b""
        seen: dict[tuple[int, str], int] = {}
        bad = 0
        for line in lines[:-1]:
            try:
                row = json.loads(line)
            except ValueError:
                bad += 1
                continue
            if row.get("type") == "result":
                key = (row["tick"], row["estimator"])
                seen[key] = seen.get(key, 0) + 1
        missing = [key for key in self.published if key not in seen]
        doubled = sum(1 for count in seen.values() if count > 1)
        dropped = self.jsonl.dropped
        blocks_ok, blocks = getattr(self, "blocks_check", (False, "registers not checked"))
        ok = not torn and not bad and not missing and not doubled and not dropped and blocks_ok
        evidence = (f"{len(lines) - 1} lines, {bad} unparsable, torn tail: {torn}; "
                    f"{len(self.published)} published results, {len(missing)} missing, "
                    f"{doubled} written twice, {dropped} dropped from the queue; Modbus: {blocks}")
        return {"fault": "integrity: published results kept", "injected_at_s": None,
                "lasts_s": 0.0, "detected_after_s": None, "recovered_after_s": None,
                "how_detected": "JSON-lines file read back after the run",
                "register_evidence": {"detected": "", "recovered": evidence}, "log": [],
                "published_before": len(self.published), "ok": ok}


def run_faults(config: Config | None = None, workdir: str | Path | None = None,
               speed: float = 1.0) -> list[dict[str, Any]]:
    """Run the scripted faults on ``config`` (default: ``LIGHT_SITE``) on the simulated clock;
    one record per fault: ``fault``, ``injected_at_s`` (simulated s since start),
    ``detected_after_s`` and ``recovered_after_s`` (simulated s after injection, None when not),
    ``how_detected`` and ``register_evidence`` (what the system block showed), the ``log`` lines
    it caused, and ``ok``; the last record checks the JSON-lines file against what was published."""
    return FaultRun(config, workdir, speed=speed).run()
