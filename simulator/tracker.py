"""Stream a simulated performer from a FASTRAK emulator on a pseudo-terminal.

``fieldsense simulate tracker --pty`` prints the port path (open it with
``fastrak://<path>?format=binary``) and streams until interrupted.

``sim://tracker`` is the same thing inside the appliance: :class:`SimTracker` starts the emulator
on a pty and reads it with the real ``fastrak://`` driver, so the real start-up, framer and
reconnection run on simulated data.

    sim://tracker?seed=2&person=1&format=ascii&faults=disconnect@5:1,garbage@8:1
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from drivers.fastrak import FastrakTracker
from drivers.url import DeviceUrl, Option, non_negative_int
from simulator.fastrak import FastrakEmulator
from simulator.faults import parse_faults
from simulator.scenario import Scenario

if TYPE_CHECKING:
    from simulator.performer import StationSource


def add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--pty", action="store_true", required=True,
                        help="serve the emulator on a pseudo-terminal (the only transport)")
    parser.add_argument("--person", type=int, default=0, help="which simulated performer")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate", type=float, default=120.0, help="records per second, all stations")
    parser.add_argument("--baud", type=int, default=115200, help="wire rate the emulator paces to")
    parser.add_argument("--link", default=None,
                        help="symlink that follows the pty across simulated unplugging")
    parser.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: never)")


def performer_source(person: int = 0, seed: int = 0, cycles: int = 4) -> StationSource:
    """The eight gestures in turn, ``cycles`` times, looping (imported here: opening another
    ``sim://`` device builds no performer)."""
    from simulator.performer import GESTURES, Performer, Person, StationSource

    performer = Performer(Person.random(person, seed))
    take = performer.take(list(GESTURES) * cycles, rate_hz=120.0)
    return StationSource(take)


def simulate_main(args: argparse.Namespace) -> int:
    stopped: list[int] = []  # the handler only appends: it may take no lock the main thread holds
    signal.signal(signal.SIGTERM, lambda signum, _frame: stopped.append(signum))
    link = args.link or str(Path(tempfile.gettempdir()) / f"fieldsense-fastrak-{args.person}")
    emulator = FastrakEmulator(performer_source(args.person, args.seed), link=link, baud=args.baud,
                               rate_hz=args.rate, seed=args.seed)
    with emulator, contextlib.suppress(KeyboardInterrupt):
        print(f"FASTRAK emulator on {emulator.port.path} (follow-me link {emulator.path})", flush=True)
        print(f"open it with: fastrak://{emulator.path}?format=binary&units=cm", flush=True)
        end = time.monotonic() + args.seconds if args.seconds > 0 else math.inf
        while not stopped and time.monotonic() < end:
            time.sleep(min(0.1, max(0.0, end - time.monotonic())))
    return 0


class PerformerScene:
    """Scene for tracker scenarios: ``render(t)`` = the sensors' poses at scene time t (s)."""

    def __init__(self, scenario: Scenario, seed: int, **overrides: Any) -> None:
        params = {**scenario.scene_params, **overrides}
        self.fps = float(params.get("rate_hz", 120.0))
        self.person = int(params.get("person", 0))
        self.source = performer_source(self.person, seed, int(params.get("cycles", 4)))

    def render(self, t: float, index: int = 0) -> dict:
        return self.source(t)

    def truth(self, t: float) -> str:
        """The gesture being made at scene time t ("rest" between them)."""
        take = self.source.take
        t = t % take.times[-1]
        return next((label for label, start, end in take.segments if start <= t <= end), "rest")


class _CountedPort:
    """The driver's serial port, counting the bytes it reads (every other call passes through)."""

    def __init__(self, port: Any) -> None:
        self._port = port
        self.bytes_read = 0

    def read(self, size: int = 1) -> bytes:
        data = self._port.read(size)
        self.bytes_read += len(data)
        return data

    def __getattr__(self, name: str) -> Any:
        return getattr(self._port, name)


class SimTracker(FastrakTracker):
    """A FASTRAK emulator on a pty, read by the real FASTRAK driver. On a SimClock the emulator
    runs in lockstep and waits until the driver has framed and stored what it sent
    (:meth:`_delivered`), so each tick sees the records that fell due before it."""

    OPTIONS = {
        **FastrakTracker.OPTIONS,
        "seed": Option(non_negative_int, 0, "random seed of the performer and the faults"),
        "person": Option(non_negative_int, None, "which simulated performer (default: the scenario's)"),
        "faults": Option(parse_faults, (), "kind@start_s+duration_s,... (stall, disconnect, garbage)"),
    }

    def __init__(self, url: DeviceUrl, scenario: Scenario, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)
        overrides = {} if self.options["person"] is None else {"person": self.options["person"]}
        self.scene = PerformerScene(scenario, self.options["seed"], **overrides)
        self.emulator: FastrakEmulator | None = None  # made on first open: building opens nothing
        self._link_dir: tempfile.TemporaryDirectory[str] | None = None
        self._pending = sorted(self.options["faults"], key=lambda f: f.start_s)
        self._started_at: float | None = None
        self._fed = 0  # bytes the driver handed to its framer since the port was opened
        self._unstored = False  # the framer gave records the reader has not stored yet
        feed = self.framer.feed

        def counted_feed(data: bytes, arrival: float) -> list:
            records = feed(data, arrival)
            self._fed += len(data)
            self._unstored = bool(records)
            return records

        self.framer.feed = counted_feed  # type: ignore[method-assign]  # counts the bytes fed, on this instance

    def _delivered(self) -> bool:
        """Everything the emulator wrote is read, framed and stored by the driver (or the driver
        has no port open: starting, reconnecting or closed, it is not waited for)."""
        port = self._serial
        emulator = self.emulator
        if emulator is None or not isinstance(port, _CountedPort):
            return True
        # the pty passes bytes on asynchronously (an empty queue may still have bytes in flight):
        # count them in, all that were written since the start-up's "C"
        return port.bytes_read >= emulator.stream_bytes and port.bytes_read == self._fed \
            and not self._unstored

    def _store(self, sample: Any) -> None:
        super()._store(sample)
        self._unstored = False

    def inject(self, kind: str, duration_s: float) -> None:
        """Start a fault now: stall, disconnect or garbage (garbage also drops bytes)."""
        if self.emulator is None:
            raise RuntimeError("the simulated tracker has not been started")
        if kind == "garbage":
            self.emulator.inject("drop", duration_s)
        self.emulator.inject(kind, duration_s)

    def _open(self) -> None:
        self._hold_clock(True)  # the start-up runs in real time: on a SimClock, time waits for it
        try:
            if self.emulator is None:
                self._link_dir = tempfile.TemporaryDirectory(prefix="fieldsense-fastrak-")
                self.emulator = FastrakEmulator(self.scene.render,
                                                link=str(Path(self._link_dir.name) / "tty"),
                                                rate_hz=self.scene.fps, baud=self.options["baud"],
                                                seed=self.options["seed"], clock=self.clock,
                                                delivered=self._delivered).start()
                self.port_path = self.emulator.path
                self._started_at = self.clock.now()
            super()._open()
            self._serial = _CountedPort(self._serial)
            self._fed = 0
            self._await_lockstep()
        finally:
            self._hold_clock(False)

    def _await_lockstep(self) -> None:
        """On a SimClock, hold the clock until the emulator streams in lockstep (it takes up the
        start-up's last command ``C`` in its own thread), at most 2 s of real time."""
        if not hasattr(self.clock, "join") or self.emulator is None:
            return
        deadline = time.monotonic() + 2.0
        while not self.emulator.in_lockstep and time.monotonic() < deadline and not self._stop.is_set():
            time.sleep(0.001)

    def _hold_clock(self, hold: bool) -> None:
        """On a SimClock, make this reader thread a lockstep participant (the clock waits for it)
        or let go again; nothing on a real clock."""
        step = getattr(self.clock, "join" if hold else "leave", None)
        if step is not None:
            step()

    def _read(self):  # -> TrackerBatch | None
        while self._pending and self.clock.now() - (self._started_at or 0.0) >= self._pending[0].start_s:
            fault = self._pending.pop(0)
            self.inject(fault.kind, fault.duration_s)
        return super()._read()

    def close(self) -> None:
        super().close()
        if self.emulator is not None:
            self.emulator.close()
        if self._link_dir is not None:
            self._link_dir.cleanup()
