"""``fastrak://`` Polhemus FASTRAK magnetic tracker over a serial port (pyserial, 8N1).

    fastrak:///dev/ttyUSB0?baud=115200&format=binary&units=cm&stations=1,2,3,4

Start-up (reference: shared/reference/fastrak-protocol.md section 7): stop continuous mode
(``c``), drain, status check (``S``: a 55-byte record starting ``2``), per station enable or
disable (``l<n>,1``) and its output list (``O<n>,2,11,1``: position, quaternion, CR LF, or
``2,4,1`` with Euler angles), units (``u`` cm / ``U`` in), format (``f`` binary / ``F`` ASCII),
then continuous mode (``C``). Records are cut by :class:`drivers.fastrak_protocol.RecordFramer`.
A pulled cable shows up as a read error; the supervisor in ``drivers.base`` reopens the port and
this start-up runs again.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import serial

from appliance.errors import DeviceOpenError, DeviceReadError, DeviceUrlError
from drivers.base import Tracker
from drivers.fastrak_protocol import OutputList, RecordFramer
from drivers.samples import TrackerBatch
from drivers.url import DeviceUrl, Option, choice

BAUDS = (2400, 4800, 9600, 19200, 38400, 57600, 115200)
STATUS_LEN = 55
READ_WINDOW_S = 0.2  # _read returns None after this long without a record
MAX_JUNK_BYTES = 8192  # this many bytes without one record: re-run the start-up
CLEAN_AFTER_S = 1.0  # line noise is over after this long (device clock) without skipped bytes


def _baud(text: str) -> int:
    value = int(text)
    if value not in BAUDS:
        raise ValueError(f"{value} is not one of {', '.join(map(str, BAUDS))}")
    return value


def _stations(text: str) -> tuple[int, ...]:
    values = tuple(sorted({int(p) for p in text.split(",") if p.strip()}))
    if not values or any(v not in (1, 2, 3, 4) for v in values):
        raise ValueError("stations are numbers 1-4, comma separated")
    return values


class FastrakTracker(Tracker):
    """A FASTRAK on a serial port; ``url.target`` is the port path."""

    OPTIONS = {
        "baud": Option(_baud, 115200, "serial rate: 2400 ... 115200 (8N1)"),
        "format": Option(choice("binary", "ascii"), "binary", "record format: binary (f) or ascii (F)"),
        "units": Option(choice("cm", "in"), "cm", "position units: cm (u) or in (U)"),
        "stations": Option(_stations, (1, 2, 3, 4), "enabled stations, e.g. 1,2,3,4"),
        "orientation": Option(choice("quaternion", "euler"), "quaternion",
                              "orientation item: quaternion (11) or Euler az,el,roll (4)"),
        "items": Option(OutputList.parse, None,
                        "full output list instead, e.g. 0,2,0,0,11,1 (items 0,1,2,3,4,5,6,7,11,16,52,54,61)"),
    }

    def __init__(self, url: DeviceUrl, **kwargs: Any) -> None:
        super().__init__(url, **kwargs)
        if not url.target:
            raise DeviceUrlError(f"device URL {url.text!r}: no serial port path")
        self.port_path = url.target
        angle_item = 11 if self.options["orientation"] == "quaternion" else 4
        self.output_list = self.options["items"] or OutputList((2, angle_item, 1))
        self.framer = RecordFramer({s: self.output_list for s in self.options["stations"]},
                                   self.options["format"], self.options["units"])
        self.system_flags: int | None = None
        self._serial: serial.Serial | None = None
        self._batches = 0
        self._junk = 0  # bytes read since the last record
        self._noise_since: float | None = None  # device clock time of the first skipped byte
        self._noise_last = 0.0
        self._noise_from = 0  # skipped_bytes when the noise began
        # called on the reader thread with every chunk of bytes the line gave while streaming
        # and the time the framer stamps them with (epoch s): a recorder's tap, no second reader
        self.raw_tap: Callable[[bytes, float], None] | None = None

    def counters(self) -> dict[str, int]:
        """Fault counters for the status registers (see ``appliance.loop.Loop.counters``)."""
        return {"serial_skipped_bytes": self.framer.stats.skipped_bytes}

    def _watch_noise(self, skipped_before: int) -> None:
        """Log once when bytes that are not records arrive and once when the line is clean."""
        stats, now = self.framer.stats, self.clock.now()
        if stats.skipped_bytes > skipped_before:
            self._noise_last = now
            if self._noise_since is None:
                self._noise_since, self._noise_from = now, skipped_before
                self.log.warning("device %s (%s): line noise: bytes that are not records, "
                                 "resynchronising on record headers", self.name, self.port_path)
        elif self._noise_since is not None and now - self._noise_last > CLEAN_AFTER_S:
            self.log.warning("device %s (%s): line clean again after %.1f s; %d bytes skipped, "
                             "records parse", self.name, self.port_path, self._noise_last -
                             self._noise_since, stats.skipped_bytes - self._noise_from)
            self._noise_since = None

    # -- open / close -----------------------------------------------------------------------
    def _open(self) -> None:
        try:
            self._serial = serial.Serial(self.port_path, self.options["baud"], bytesize=8,
                                         parity=serial.PARITY_NONE, stopbits=1, timeout=0.05,
                                         write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceOpenError(f"{self.port_path}: cannot open serial port: {exc}") from exc
        try:
            self._start_up()
        except (serial.SerialException, OSError) as exc:
            self._close()
            raise DeviceOpenError(f"{self.port_path}: start-up failed: {exc}") from exc
        except DeviceOpenError:
            self._close()
            raise
        self.framer.reset()
        self._junk = 0

    def _start_up(self) -> None:
        self._send(b"c")
        self._drain(0.1)
        self._send(b"S")
        self.system_flags = self._read_status()
        enabled = self.options["stations"]
        for station in (1, 2, 3, 4):
            self._send(f"l{station},{1 if station in enabled else 0}\r".encode())
            if station in enabled:
                self._send(self.output_list.command(station))
        self._check_stations(enabled)
        self._send(b"u" if self.options["units"] == "cm" else b"U")
        self._send(b"f" if self.options["format"] == "binary" else b"F")
        self._send(b"C")

    def _send(self, command: bytes) -> None:
        assert self._serial is not None
        self._serial.write(command)
        self._serial.flush()
        time.sleep(0.01)  # the manual's drivers pause between configuration commands

    def _drain(self, quiet_s: float) -> None:
        """Read and drop bytes until the line has been quiet for ``quiet_s`` (max 2 s)."""
        assert self._serial is not None
        deadline = time.monotonic() + 2.0
        last = time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - last < quiet_s:
            if self._serial.read(4096):
                last = time.monotonic()
        self._serial.reset_input_buffer()

    def _reply(self, marker: bytes, length: int, timeout_s: float = 1.0) -> bytes:
        """The first ``length``-byte reply that starts with ``marker`` and ends in CR LF."""
        assert self._serial is not None
        data = bytearray()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            data += self._serial.read(max(1, self._serial.in_waiting))
            at = data.find(marker)
            if at >= 0 and len(data) >= at + length:
                reply = bytes(data[at:at + length])
                if reply.endswith(b"\r\n"):
                    return reply
                del data[:at + 1]
        raise DeviceOpenError(
            f"{self.port_path}: no {marker.decode()!r} reply within {timeout_s} s "
            f"(is a FASTRAK connected, powered and set to {self.options['baud']} baud?); "
            f"got {bytes(data[:60])!r}"
        )

    def _read_status(self) -> int:
        reply = self._reply(b"2", STATUS_LEN)
        try:
            return int(reply[3:6].decode("ascii"), 16)
        except ValueError as exc:
            raise DeviceOpenError(f"{self.port_path}: bad status record {reply!r}") from exc

    def _check_stations(self, enabled: tuple[int, ...]) -> None:
        self._send(b"l1\r")
        reply = self._reply(b"21l", 9)
        states = reply[3:7].decode("ascii", "replace")
        missing = [s for s in enabled if states[s - 1] != "1"]
        if missing:
            raise DeviceOpenError(f"{self.port_path}: station(s) {missing} did not enable (states {states})")

    def _close(self) -> None:
        port, self._serial = self._serial, None
        if port is None:
            return
        try:
            if port.is_open:
                port.write(b"c")
        except (serial.SerialException, OSError):
            pass  # a pulled cable: nothing to tell the tracker
        finally:
            port.close()

    # -- reading ----------------------------------------------------------------------------
    def _read(self) -> TrackerBatch | None:
        if self._serial is None:
            raise DeviceReadError(f"{self.port_path}: port is not open")
        deadline = time.monotonic() + READ_WINDOW_S
        while time.monotonic() < deadline and not self._stop.is_set():
            try:
                data = self._serial.read(max(1, self._serial.in_waiting))
            except (serial.SerialException, OSError) as exc:
                raise DeviceReadError(f"{self.port_path}: serial read failed (cable pulled?): {exc}") \
                    from exc
            if not data:
                continue
            skipped = self.framer.stats.skipped_bytes
            stamp = self.clock.wall()
            if self.raw_tap is not None:
                self.raw_tap(data, stamp)
            records = self.framer.feed(data, stamp)
            self._watch_noise(skipped)
            self._junk = 0 if records else self._junk + len(data)
            if self._junk > MAX_JUNK_BYTES:
                self._junk = 0
                raise DeviceReadError(
                    f"{self.port_path}: {MAX_JUNK_BYTES} bytes without a valid record "
                    f"({self.framer.stats.skipped_bytes - skipped} skipped in the last read): "
                    f"wrong baud or format, or line noise; restarting")
            if records:
                self._batches += 1
                return TrackerBatch(tuple(records), timestamp=records[-1].timestamp,
                                    sequence=self._batches)
        return None
