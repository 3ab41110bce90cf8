"""A FASTRAK emulator on a pseudo-terminal: answers the commands the driver sends and streams
records of a pose source (the simulated performer) at 120 Hz divided among enabled stations.

It honours ``c``/``C``/``P`` (stop, continuous, one poll), ``F``/``f`` (ASCII/binary), ``U``/``u``
(inch/cm), ``S`` (55-byte status), ``l<n>,s`` and ``l<n>`` (station enable / states), ``O<n>,...``
and ``O<n>`` (output lists), ``^Y`` (power-on defaults); other known parameterised commands are
accepted and ignored, unknown ones answer an error record. Bytes go out no faster than the baud
rate allows (10 bits a byte); a cycle that does not fit the wire is discarded, like the tracker.

Faults (``inject(kind, seconds)``, timed on ``fault_clock``, real time by default): ``garbage``
(random bytes between records), ``drop`` (bytes of records lost at random), ``stall`` (nothing
sent), ``disconnect`` (the cable is pulled: the pty is hung up, and re-created when the fault ends;
``link`` is a symlink that follows it, like a udev ``/dev/serial/by-id`` name).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from drivers.fastrak_protocol import OutputList, encode_record
from simulator.pty import PtyPort

FAULT_KINDS = ("garbage", "drop", "stall", "disconnect")
PARAMETERISED = frozenset(b"OlHxvyeRBbo")  # commands that end in CR
IMMEDIATE = frozenset(b"cCPFfUuS\x19")
CYCLE_HZ = 120.0


@dataclass(frozen=True, slots=True)
class StationPose:
    """One sensor's pose: position in cm (tracker frame), quaternion (w, x, y, z)."""

    position_cm: tuple[float, float, float]
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


PoseSource = Callable[[float], Mapping[int, StationPose]]


def still_source(t: float) -> dict[int, StationPose]:
    """Four sensors at rest, a slow sway on the wrist (when no performer is given)."""
    sway = 2.0 * np.sin(2 * np.pi * 0.5 * t)
    return {1: StationPose((30.0, 0.0, 0.0)), 2: StationPose((30.0, 18.0, -20.0)),
            3: StationPose((30.0, 20.0, 8.0)), 4: StationPose((30.0 + sway, 21.0, 34.0))}


class FastrakEmulator:
    """The device side of a FASTRAK. ``start()`` runs it in a thread; ``close()`` stops it and
    closes the pty. ``rate_hz`` is the record rate shared by the enabled stations (each gets
    rate_hz / N; 0: as fast as the wire allows)."""

    def __init__(self, source: PoseSource = still_source, *, link: str | None = None,
                 baud: int = 115200, rate_hz: float = CYCLE_HZ, seed: int = 0,
                 stations_present: tuple[int, ...] = (1, 2, 3, 4), drop_probability: float = 0.01,
                 fault_clock: Callable[[], float] = time.monotonic) -> None:
        self.source = source
        self.fault_clock = fault_clock  # fault windows run on this (the appliance's clock in sim://)
        self.port = PtyPort()
        self.link = link
        self.baud = baud
        self.rate_hz = rate_hz
        self.present = stations_present
        self.drop_probability = drop_probability
        self.rng = np.random.default_rng(seed)
        self.records_sent = 0
        self.cycles_discarded = 0
        self._faults: list[tuple[str, float]] = []  # (kind, end monotonic)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self._power_on()
        self._update_link()

    @property
    def path(self) -> str:
        """What a driver opens: the symlink when there is one, else the pty."""
        return self.link or self.port.path

    # -- state ------------------------------------------------------------------------------
    def _power_on(self) -> None:
        self.continuous = False
        self.fmt = "ascii"
        self.units = "in"
        self.enabled = {s: s in self.present for s in (1, 2, 3, 4)}
        self.lists = {s: OutputList((2, 4, 1)) for s in (1, 2, 3, 4)}
        self._command = bytearray()

    def _update_link(self) -> None:
        if not self.link:
            return
        tmp = f"{self.link}.new"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(self.port.path, tmp)
        os.replace(tmp, self.link)

    # -- public -----------------------------------------------------------------------------
    def start(self) -> FastrakEmulator:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="fastrak-emulator", daemon=True)
            self._thread.start()
        return self

    def inject(self, kind: str, duration_s: float) -> None:
        if kind not in FAULT_KINDS:
            raise ValueError(f"fault {kind!r} is not one of {', '.join(FAULT_KINDS)}")
        with self._lock:
            self._faults.append((kind, self.fault_clock() + duration_s))

    def active(self, kind: str) -> bool:
        now = self.fault_clock()
        with self._lock:
            return any(k == kind and now < end for k, end in self._faults)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.port.close()
        if self.link and os.path.islink(self.link):
            os.unlink(self.link)

    def __enter__(self) -> FastrakEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the device loop --------------------------------------------------------------------
    def _run(self) -> None:
        next_cycle = time.monotonic()
        wire_free = time.monotonic()
        hung_up = False
        while not self._stop.is_set():
            if self.active("disconnect"):
                if not hung_up:
                    self.port.hangup()
                    hung_up = True
                self._stop.wait(0.02)
                continue
            if hung_up:
                self.port.reopen()
                self._update_link()
                hung_up = False
            now = time.monotonic()
            wait = max(0.0, min(next_cycle - now, 0.05)) if self.continuous else 0.05
            incoming = self.port.read(4096, timeout=wait)
            if incoming:
                self._handle_bytes(incoming)
            now = time.monotonic()
            if not self.continuous or now < next_cycle:
                continue
            frame = self._cycle_bytes(now - self._t0)
            stations = max(1, sum(self.enabled.values()))
            period = stations / self.rate_hz if self.rate_hz > 0 else len(frame) * 10.0 / self.baud
            next_cycle = max(next_cycle + period, now - period)
            if wire_free > now + period:
                self.cycles_discarded += 1  # the wire is still busy: the tracker drops solutions
                continue
            if not self.active("stall"):
                self.port.write(frame)
                wire_free = max(wire_free, now) + len(frame) * 10.0 / self.baud
            time.sleep(max(0.0, min(wire_free - time.monotonic(), 0.05)))

    def _cycle_bytes(self, t: float) -> bytes:
        poses = self.source(t)
        out = bytearray()
        for station in (1, 2, 3, 4):
            if not self.enabled[station] or station not in poses:
                continue
            if self.active("garbage"):
                out += self.rng.integers(0, 256, int(self.rng.integers(1, 40)), dtype=np.uint8).tobytes()
            record = self._record(station, poses[station])
            if self.active("drop"):
                keep = self.rng.random(len(record)) >= self.drop_probability
                record = bytes(np.frombuffer(record, np.uint8)[keep])
            out += record
            self.records_sent += 1
        return bytes(out)

    def _record(self, station: int, pose: StationPose) -> bytes:
        scale = 1.0 if self.units == "cm" else 1.0 / 2.54
        w, x, y, z = pose.quaternion
        euler = Rotation.from_quat([x, y, z, w]).as_euler("ZYX", degrees=True)
        return encode_record(station, self.lists[station], self.fmt,
                             position=[v * scale for v in pose.position_cm],
                             quaternion=pose.quaternion, euler_deg=euler)

    # -- commands ---------------------------------------------------------------------------
    def _handle_bytes(self, data: bytes) -> None:
        for byte in data:
            if self._command:
                if byte in (0x0D, 0x0A):
                    command, self._command = bytes(self._command), bytearray()
                    self._parameterised(command)
                else:
                    self._command.append(byte)
            elif byte in PARAMETERISED:
                self._command.append(byte)
            elif byte in IMMEDIATE:
                self._immediate(byte)
            elif byte not in (0x0D, 0x0A, 0x20):
                self._error(bytes([byte]))

    def _immediate(self, byte: int) -> None:
        char = chr(byte)
        if char == "c":
            self.continuous = False
        elif char == "C":
            self.continuous = True
        elif char == "P":
            self.port.write(self._cycle_bytes(time.monotonic() - self._t0))
        elif char in "Ff":
            self.fmt = "ascii" if char == "F" else "binary"
        elif char in "Uu":
            self.units = "in" if char == "U" else "cm"
        elif char == "S":
            self.port.write(self._status())
        elif byte == 0x19:
            self._power_on()

    def _status(self) -> bytes:
        flags = (0x01 if self.fmt == "binary" else 0) | (0x02 if self.units == "cm" else 0) \
            | (0x20 if self.continuous else 0)
        text = f"21S{flags:03X}  0      3.0  " + "FIELDSENSE FASTRAK EMULATOR".ljust(32)
        return text[:53].ljust(53).encode() + b"\r\n"

    def _parameterised(self, command: bytes) -> None:
        letter, args = chr(command[0]), command[1:].decode("ascii", "replace")
        parts = [p.strip() for p in args.split(",")]
        try:
            station = int(parts[0]) if parts[0] else 1
        except ValueError:
            return self._error(command)
        if letter in "Ol" and station not in (1, 2, 3, 4):
            return self._error(command)
        if letter == "l" and len(parts) == 1:
            states = "".join("1" if self.enabled[s] else "0" for s in (1, 2, 3, 4))
            self.port.write(f"2{station}l{states}\r\n".encode())
        elif letter == "l":
            self.enabled[station] = parts[1] == "1" and station in self.present
        elif letter == "O" and len(parts) == 1:
            items = "".join(f"{i:2d}" for i in self.lists[station].items)
            self.port.write(f"2{station}O{items}\r\n".encode())
        elif letter == "O":
            try:
                self.lists[station] = OutputList.parse(",".join(parts[1:]))
            except ValueError:
                return self._error(command)
        return None

    def _error(self, command: bytes) -> None:
        echo = command.decode("ascii", "replace")[:20]
        self.port.write(f"2 E*ERROR* {echo} *ERROR* EC -99\r\n".encode())
