"""The faults of the fault suite (``appliance.harness.faults.suite``), one class each: ``inject`` the
fault, then say from the system block (read through Modbus every tick) when it is detected and
when it is over. ``default_steps`` picks them for an appliance's devices."""

from __future__ import annotations

import os
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from appliance.daemon import Appliance
from drivers.base import DeviceState
from drivers.samples import DeviceKind
from firmware_bridge.regmap import FaultBit
from simulator.faults import ModbusFlood, malformed_frames, send_malformed
from simulator.hostile import Burst, Hostile, IdleHorde, Pipeliner, Slowloris

if TYPE_CHECKING:
    from appliance.harness.faults.suite import FaultRun


def counter_fault(run: FaultRun, counter: str, since: int, bit: int, note: str = "") -> str:
    """The evidence once the system-block ``counter`` has grown past ``since`` and latched
    ``bit`` in ``fault_flags``; "" before."""
    grown = run.register(counter) - since
    if grown > 0 and run.flags() & bit:
        return f"{counter} +{grown}, fault_flags bit {bit}" + (f" ({note})" if note else "")
    return ""


class Step:
    """One fault: ``inject``, then ``detected`` and ``recovered`` are asked every tick; each
    returns "" while not yet, else the register evidence. ``lasts_s``: how long the fault itself
    lasts (simulated seconds; the suite undoes it after that when it must)."""

    name = ""
    lasts_s = 0.0
    log_words: tuple[str, ...] = ()  # log lines naming what this fault touches
    problem = ""  # set by a step whose recovery failed in a way worth reporting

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
        run.appliance.devices[self.device].inject(self.kind, self.lasts_s)  # type: ignore[attr-defined]  # a sim:// device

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
        return counter_fault(run, "serial_skipped_bytes", self.skipped, FaultBit.LINE_NOISE, "line noise")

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
        host, port = run.server.address  # type: ignore[misc]  # bound once the appliance runs
        self.flood = ModbusFlood(host, port, run.unit, self.lasts_s, source="127.0.0.2").start()
        run.helpers.append(self.flood)

    def detected(self, run: FaultRun) -> str:
        return counter_fault(run, "modbus_throttled", self.throttled, FaultBit.MODBUS_THROTTLED)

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
        host, port = run.server.address  # type: ignore[misc]  # bound once the appliance runs

        def send() -> None:
            self.outcomes = send_malformed(host, port, run.unit)

        self.thread = threading.Thread(target=send, name="fault-modbus-malformed", daemon=True)
        self.thread.start()
        run.helpers.append(self.thread)

    def detected(self, run: FaultRun) -> str:
        return counter_fault(run, "modbus_malformed", self.malformed, FaultBit.MODBUS_MALFORMED)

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


class HostileStep(Step):
    """A hostile Modbus TCP client (``simulator.hostile``) for ``lasts_s`` real seconds, from its
    own address; the suite's client reads every tick meanwhile and must never fail. Detected by
    ``counter`` growing past its value at injection (with ``bit`` latched when it has one), or
    for the pipeliner by every request answered once, in order; over when the client is gone,
    its slots are free and the suite's client was served throughout."""

    log_words = ("modbus tcp",)

    def __init__(self, name: str, make: type[Hostile], lasts_s: float, counter: str = "",
                 bit: int = 0, **options: float) -> None:
        self.name, self.make, self.lasts_s = name, make, lasts_s
        self.counter, self.bit, self.options = counter, bit, options

    def inject(self, run: FaultRun) -> None:
        self.since = run.register(self.counter) if self.counter else 0
        run.reset_client_figures()
        host, port = run.server.address  # type: ignore[misc]  # bound once the appliance runs
        self.client = self.make(host, port, self.lasts_s, "127.0.0.3", run.unit, **self.options)
        self.client.start()
        run.helpers.append(self.client)
        self.most_slots = 0

    def detected(self, run: FaultRun) -> str:
        self.most_slots = max(self.most_slots, run.server.gate.active)
        if not self.counter:
            figures = self.client.figures
            if figures and figures["answered"] == figures["sent"] and figures["in_order"]:
                return f"{figures['sent']} pipelined requests, each answered once in order"
            return ""
        grown = run.register(self.counter) - self.since
        if grown > 0 and (not self.bit or run.flags() & self.bit):
            return f"{self.counter} +{grown}" + (f", fault_flags bit {self.bit}" if self.bit else "")
        return ""

    def recovered(self, run: FaultRun) -> str:
        self.most_slots = max(self.most_slots, run.server.gate.active)
        if not self.client.done() or run.server.gate.active > 1 or run.client_failures:
            return ""
        return (f"{self.client.name} client: {self.client.figures}; at most {self.most_slots} "
                f"connections; the other client: {run.client_reads} reads, 0 failed, slowest "
                f"{run.client_worst_s * 1e3:.0f} ms")


def hostile_steps() -> list[Step]:
    """The hostile clients of ``simulator.hostile``, one after another."""
    return [
        HostileStep("modbus client pipelines requests", Pipeliner, 1.0, batch=200),
        HostileStep("modbus client bursts 64 KiB and leaves", Burst, 1.0, "modbus_throttled",
                    FaultBit.MODBUS_THROTTLED, clients=4),
        HostileStep("modbus slowloris clients", Slowloris, 2.5, "modbus_malformed",
                    FaultBit.MODBUS_MALFORMED, connections=16, interval_s=0.3),
        HostileStep("modbus idle connections hold every slot", IdleHorde, 2.0, "modbus_refused",
                    connections=40),
    ]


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
        point(run.jsonl_link, "/dev/full")

    def undo(self, run: FaultRun) -> None:
        point(run.jsonl_link, run.jsonl_file)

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
        self.tick = run.snapshot.system.ticks_run
        self.skipped = run.snapshot.system.skipped_ticks
        run.clock.step_wall(self.seconds)

    def detected(self, run: FaultRun) -> str:
        return counter_fault(run, "clock_steps", self.steps, FaultBit.CLOCK_STEP, "clock step")

    def recovered(self, run: FaultRun) -> str:
        system = run.snapshot.system
        ticks = system.ticks_run - self.tick
        expected = round(run.since_injection() * system.target_rate_hz)
        wall_error = abs(run.register("wall_time") - run.clock.wall())
        if ticks < system.target_rate_hz or abs(ticks - expected) > 1 or wall_error > 1.5:
            return ""
        return (f"{ticks} ticks in {run.since_injection():.2f} s on the monotonic clock "
                f"(skipped +{system.skipped_ticks - self.skipped}); wall_time follows the new "
                f"clock ({self.seconds:+.0f} s)")


def point(link: Path, target: str | Path) -> None:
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
    steps += [ModbusFloodStep(2.0), MalformedStep(), *hostile_steps(), DiskFull(2.0),
              ClockStep(-45.0)]
    return steps
