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
from appliance.harness.faults.steps import Step, default_steps, point
from appliance.outputs.jsonl import JsonlConfig, JsonlOutput
from appliance.snapshot import Snapshot
from drivers.base import DeviceState
from firmware_bridge.config import ModbusConfig, ModbusTcpConfig
from firmware_bridge.decode import decode_block
from firmware_bridge.servers import ModbusTcpOutput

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
# statuses that are an estimator answering on its input (not waiting, stale or failing): the sun
# below the horizon and a background being relearnt after a gap are answers, not faults
ANSWERS = (Status.VALID, Status.NOT_VISIBLE, Status.CALIBRATING)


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
        # the fault under way (set by _inject) and the record waiting for its log lines
        self.step: Step | None = None
        self.flags_before = self.injected_tick = self.log_from = 0
        self.injected_at = self.injected_wall = 0.0
        self.detected_at: float | None = None
        self.undone = False
        self.detection = self.recovery = ""
        self.open_record: dict[str, Any] | None = None
        self.blocks_check: tuple[bool, str] = (False, "registers not checked")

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
        """", answering again ..." once every estimator reading ``device`` has published an answer
        (``ANSWERS``) on data from after the fault ended; None before; "" when none reads it."""
        wired = [name for name, spec in self.config.estimators.items()
                 if device in spec.devices.values() and spec.enabled]
        if not wired:
            return ""
        since = self.injected_wall + self.step.lasts_s
        if all(self.last_valid.get(name, (-1.0, Status.NO_DATA))[0] >= since for name in wired):
            answers = ", ".join(f"{name} {self.last_valid[name][1].name.lower()}" for name in wired)
            return f", answering again on fresh data: {answers}"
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
        point(self.jsonl_link, self.jsonl_file)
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
        self.last_valid: dict[str, tuple[float, Status]] = {}  # last fresh answer: (data time, status)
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
                    self.published.append((snapshot.slot, name))
                if result.status in ANSWERS and result.data_time is not None:
                    self.last_valid[name] = (result.data_time, result.status)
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
        self.injected_tick = self.snapshot.slot
        self.undone = False
        self.detection = self.recovery = ""
        self.detected_at = None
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
        record, self.open_record = self.open_record, None
        if record is None:
            return
        words = self.step.log_words
        record["log"] = [text for _, text in self.log_lines[self.log_from:]
                         if any(word in text for word in words) and log.name not in text][:8]
        record["ok"] = record["ok"] and bool(record["log"])

    def _finish(self, ok: bool) -> None:
        step = self.step
        assert step is not None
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
                                  "recovered": self.recovery or step.problem or "not recovered"},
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
        blocks_ok, blocks = self.blocks_check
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
