"""Faults on demand for simulated devices: stall, disconnect (and come back), garbage.

Schedule them in the URL, ``faults=stall@5:2,disconnect@10:3,garbage@20:1`` (kind @ seconds
after the device first opens : seconds it lasts), or inject them at run time with ``inject``.

Also faults from the network side for the fault suite (``appliance.harness.faults.suite``): a Modbus TCP
client that floods requests, and malformed Modbus TCP frames.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import dataclass

from appliance.clock import Clock

KINDS = ("stall", "disconnect", "garbage")


@dataclass(frozen=True, slots=True)
class Fault:
    kind: str
    start_s: float
    duration_s: float


def parse_faults(text: str) -> tuple[Fault, ...]:
    faults = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            kind, rest = part.split("@")
            start, duration = rest.split(":")
            fault = Fault(kind, float(start), float(duration))
        except ValueError:
            raise ValueError(f"{part!r} is not kind@start:duration") from None
        if kind not in KINDS:
            raise ValueError(f"{kind!r} is not one of {', '.join(KINDS)}")
        if fault.start_s < 0 or fault.duration_s <= 0:
            raise ValueError(f"{part!r}: start must be >= 0 and duration > 0")
        faults.append(fault)
    return tuple(faults)


class FaultPlan:
    """Which faults are active now, on the device's clock (times relative to the first open)."""

    def __init__(self, clock: Clock, scheduled: tuple[Fault, ...] = ()) -> None:
        self.clock = clock
        self._faults = list(scheduled)
        self._origin: float | None = None
        self._lock = threading.Lock()

    def begin(self) -> None:
        if self._origin is None:
            self._origin = self.clock.now()

    def inject(self, kind: str, duration_s: float) -> None:
        """Start a fault now, lasting ``duration_s`` seconds."""
        if kind not in KINDS:
            raise ValueError(f"fault {kind!r} is not one of {', '.join(KINDS)}")
        self.begin()
        assert self._origin is not None
        with self._lock:
            self._faults.append(Fault(kind, self.clock.now() - self._origin, duration_s))

    def active(self, kind: str) -> bool:
        if self._origin is None:
            return False
        elapsed = self.clock.now() - self._origin
        with self._lock:
            return any(f.kind == kind and f.start_s <= elapsed < f.start_s + f.duration_s
                       for f in self._faults)


# ---- faults of the network side: a Modbus TCP client that floods, one that sends bad frames


class ModbusFlood:
    """A Modbus TCP client (pymodbus) reading as fast as it can for ``seconds`` of real time,
    in a thread: ``start()``, then ``join()``; counts replies and failed requests."""

    def __init__(self, host: str, port: int, unit: int = 1, seconds: float = 2.0,
                 source: str = "") -> None:
        self.host, self.port, self.unit, self.seconds = host, port, unit, seconds
        self.source = source  # local address to connect from ("": any)
        self.replies = 0
        self.failures = 0
        self.elapsed_s = 0.0
        self._thread = threading.Thread(target=self._run, name="fault-modbus-flood", daemon=True)

    def start(self) -> ModbusFlood:
        self._thread.start()
        return self

    def done(self) -> bool:
        return not self._thread.is_alive()

    def join(self) -> None:
        self._thread.join(timeout=self.seconds + 10.0)

    def _run(self) -> None:
        from pymodbus.client import ModbusTcpClient
        from pymodbus.exceptions import ModbusException

        client = ModbusTcpClient(self.host, port=self.port, timeout=2.0, retries=0,
                                 source_address=(self.source, 0) if self.source else None)
        began = time.monotonic()
        try:
            client.connect()
            while time.monotonic() - began < self.seconds:
                try:
                    reply = client.read_input_registers(0, count=10, device_id=self.unit)
                    self.replies += 0 if reply.isError() else 1
                except ModbusException:
                    self.failures += 1
                    client.connect()
        finally:
            client.close()
            self.elapsed_s = time.monotonic() - began


def _mbap(transaction: int, protocol: int, length: int, unit: int) -> bytes:
    return struct.pack(">HHHB", transaction, protocol, length, unit)


def malformed_frames(unit: int = 1) -> dict[str, tuple[bytes, str]]:
    """Bad Modbus TCP frames -> (bytes, what a sound server does): ``closed`` (it drops the
    connection) or ``exception`` (it answers with an exception response)."""
    read = bytes([4, 0, 0, 0, 1])  # read input registers 0..0
    return {
        "bad protocol id": (_mbap(1, 7, 1 + len(read), unit) + read, "closed"),
        "bad length": (_mbap(2, 0, 0, unit) + read, "closed"),
        "unknown function": (_mbap(3, 0, 2, unit) + bytes([0x41]), "exception"),
        "truncated": ((_mbap(4, 0, 1 + len(read), unit) + read)[:9], "closed"),
    }


def send_malformed(host: str, port: int, unit: int = 1, wait_s: float = 3.0) -> dict[str, str]:
    """Send each of ``malformed_frames`` on its own connection; frame name -> what happened
    (``closed``, ``exception``, ``answered`` or ``no answer``)."""
    outcomes = {}
    for name, (frame, _) in malformed_frames(unit).items():
        with socket.create_connection((host, port), timeout=wait_s) as sock:
            sock.sendall(frame)
            try:
                reply = sock.recv(260)
            except TimeoutError:
                outcomes[name] = "no answer"
                continue
            except ConnectionResetError:
                reply = b""
            if not reply:
                outcomes[name] = "closed"
            elif len(reply) >= 9 and reply[7] & 0x80:
                outcomes[name] = "exception"
            else:
                outcomes[name] = "answered"
    return outcomes
