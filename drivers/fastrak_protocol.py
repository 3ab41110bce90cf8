"""Polhemus FASTRAK record layout and a byte-level record framer (no I/O here).

A data record is a 3-byte ASCII header (``'0'``, station ``'1'..'4'``, status byte: space or a
letter) followed by the items of the station's output list (``O`` command) in order. The record
length follows from the list, so the framer hunts for a header, takes exactly that many bytes and
checks them; it never splits on whitespace or newlines (ASCII fields can touch, binary floats can
contain CR LF). On a failed check it drops one byte and hunts again, which resynchronises after
garbage and dropped bytes. Facts from ``shared/reference/fastrak-protocol.md`` sections 3-4.
"""

from __future__ import annotations

import math
import re
import struct
from bisect import bisect_right
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from drivers.samples import TrackerRecord

# item -> (name, ASCII bytes, binary bytes, values). Values 0 are separators.
ITEMS: dict[int, tuple[str, int, int, int]] = {
    0: ("space", 1, 1, 0),
    1: ("crlf", 2, 2, 0),
    2: ("position", 21, 12, 3),
    3: ("relative", 21, 12, 3),
    4: ("euler", 21, 12, 3),
    5: ("x_cosines", 21, 12, 3),
    6: ("y_cosines", 21, 12, 3),
    7: ("z_cosines", 21, 12, 3),
    11: ("quaternion", 28, 16, 4),
    16: ("stylus", 2, 2, 0),
    52: ("position", 39, 12, 3),  # extended precision: 13 ASCII bytes per value
    54: ("euler", 39, 12, 3),
    61: ("quaternion", 52, 16, 4),
}
HEADER_LEN = 3


def _item_length(item: int, fmt: str) -> int:
    """Bytes of one output-list item in an ASCII or binary record."""
    _, ascii_len, binary_len, _ = ITEMS[item]
    return ascii_len if fmt == "ascii" else binary_len


STATUS_BYTES = frozenset(b" " + bytes(range(ord("A"), ord("Z") + 1)) + bytes(range(ord("a"), ord("z") + 1)))
_ASCII_VALUE = re.compile(rb"^ *[-+ ]?\d*\.?\d+(?:[Ee][-+ ]?\d+)? *$")
MAX_POSITION = 2000.0  # cm or in; anything larger is garbage
FORMATS = ("ascii", "binary")


@dataclass(frozen=True, slots=True)
class OutputList:
    """A station's output data list, e.g. ``(2, 11, 1)`` = position, quaternion, CR LF."""

    items: tuple[int, ...]

    def __post_init__(self) -> None:
        unknown = [i for i in self.items if i not in ITEMS]
        if unknown:
            raise ValueError(f"output list items {unknown} are not supported; known: {sorted(ITEMS)}")
        if not self.items:
            raise ValueError("an output list needs at least one item")

    @classmethod
    def parse(cls, text: str) -> OutputList:
        """``"2,11,1"`` -> OutputList((2, 11, 1)); blank entries are item 0 per the manual."""
        return cls(tuple(int(p) if p.strip() else 0 for p in text.split(",")))

    def length(self, fmt: str) -> int:
        """Record length in bytes, header included."""
        return HEADER_LEN + sum(_item_length(i, fmt) for i in self.items)

    def command(self, station: int) -> bytes:
        return f"O{station},{','.join(str(i) for i in self.items)}\r".encode()

    def layout(self, fmt: str) -> list[tuple[int, int, int]]:
        """(item, offset, length) of each item inside a record."""
        offset, out = HEADER_LEN, []
        for item in self.items:
            size = _item_length(item, fmt)
            out.append((item, offset, size))
            offset += size
        return out


DEFAULT_LIST = OutputList((2, 11, 1))


def _ascii_values(chunk: bytes, count: int) -> list[float] | None:
    width = len(chunk) // count
    values = []
    for k in range(count):
        text = chunk[k * width:(k + 1) * width]
        if not _ASCII_VALUE.match(text):
            return None
        values.append(float(text.replace(b" ", b"")))
    return values


def decode_record(record: bytes, output_list: OutputList, fmt: str, units: str,
                  timestamp: float) -> TrackerRecord | None:
    """Decode one candidate record (exactly ``output_list.length(fmt)`` bytes); None when it
    fails a check: header, separators, number syntax, finite and plausible values."""
    if record[0] != 0x30 or not 0x31 <= record[1] <= 0x34 or record[2] not in STATUS_BYTES:
        return None
    fields: dict[str, list[float]] = {}
    for item, offset, size in output_list.layout(fmt):
        chunk = record[offset:offset + size]
        name, _, _, count = ITEMS[item]
        if item == 0:
            if chunk != b" ":
                return None
        elif item == 1:
            if chunk != b"\r\n":
                return None
        elif item == 16:
            if chunk not in (b" 0", b" 1", b"00", b"01"):
                return None
        elif fmt == "ascii":
            values = _ascii_values(chunk, count)
            if values is None:
                return None
            fields[name] = values
        else:
            fields[name] = list(struct.unpack(f"<{count}f", chunk))
    if not _plausible(fields):
        return None
    position = fields.get("position", [math.nan] * 3)
    quaternion = fields.get("quaternion")
    euler = fields.get("euler")
    return TrackerRecord(
        station=record[1] - 0x30,
        position=(position[0], position[1], position[2]),
        timestamp=timestamp,
        quaternion=None if quaternion is None else (quaternion[0], quaternion[1], quaternion[2],
                                                    quaternion[3]),
        euler_deg=None if euler is None else (euler[0], euler[1], euler[2]),
        status=chr(record[2]),
        units=units,
    )


def _plausible(fields: Mapping[str, list[float]]) -> bool:
    for name, values in fields.items():
        if not all(math.isfinite(v) for v in values):
            return False
        if name in ("position", "relative") and max(abs(v) for v in values) > MAX_POSITION:
            return False
        if name == "euler" and max(abs(v) for v in values) > 360.0:
            return False
        if name == "quaternion" and abs(math.sqrt(sum(v * v for v in values)) - 1.0) > 0.02:
            return False
        if name.endswith("cosines") and max(abs(v) for v in values) > 1.001:
            return False
    return True


def encode_record(station: int, output_list: OutputList, fmt: str, *,
                  position: Iterable[float] = (0.0, 0.0, 0.0),
                  quaternion: Iterable[float] = (1.0, 0.0, 0.0, 0.0),
                  euler_deg: Iterable[float] = (0.0, 0.0, 0.0), status: str = " ") -> bytes:
    """The bytes a FASTRAK sends for one record (used by the emulator and in tests)."""
    values = {"position": list(position), "quaternion": list(quaternion), "euler": list(euler_deg),
              "relative": [0.0] * 3, "x_cosines": [1.0, 0.0, 0.0], "y_cosines": [0.0, 1.0, 0.0],
              "z_cosines": [0.0, 0.0, 1.0]}
    out = bytearray(f"0{station}".encode() + status.encode("ascii")[:1])
    for item in output_list.items:
        name, ascii_len, _, count = ITEMS[item]
        if item == 0:
            out += b" "
        elif item == 1:
            out += b"\r\n"
        elif item == 16:
            out += b" 0"
        elif fmt == "binary":
            out += struct.pack(f"<{count}f", *values[name])
        else:
            out += b"".join(_ascii_field(v, ascii_len // count, name) for v in values[name])
    return bytes(out)


def _ascii_field(value: float, width: int, name: str) -> bytes:
    if width == 13:
        text = f"{value:.5E}"  # Sx.xxxxxESxxb: sign column, mantissa, exponent, blank
        return ((text if text.startswith("-") else " " + text) + " ").encode()
    decimals = 4 if name in ("quaternion", "x_cosines", "y_cosines", "z_cosines") else 2
    text = f"{value:.{decimals}f}"
    if len(text) > width:
        raise ValueError(f"{name} value {value} does not fit a {width}-byte field")
    return text.rjust(width).encode()


@dataclass(slots=True)
class FramerStats:
    records: int = 0
    skipped_bytes: int = 0  # bytes dropped while hunting for a header (garbage, replies)
    resyncs: int = 0  # times the framer lost a record boundary and had to hunt


@dataclass
class RecordFramer:
    """Turns a byte stream into TrackerRecords. ``feed(data, arrival)`` takes each chunk with its
    host arrival time (epoch s); a record carries the arrival time of the chunk its header came
    in. ``lists`` maps enabled station -> its output list."""

    lists: Mapping[int, OutputList]
    fmt: str = "binary"
    units: str = "cm"
    stats: FramerStats = field(default_factory=FramerStats)

    def __post_init__(self) -> None:
        if self.fmt not in FORMATS:
            raise ValueError(f"format {self.fmt!r} is not one of {FORMATS}")
        self._buffer = bytearray()
        self._base = 0  # stream offset of _buffer[0]
        self._chunk_starts: list[int] = []
        self._chunk_times: list[float] = []
        self._stations = {0x30 + s: s for s in self.lists}
        self._hunting = False

    def feed(self, data: bytes, arrival: float) -> list[TrackerRecord]:
        if data:
            self._chunk_starts.append(self._base + len(self._buffer))
            self._chunk_times.append(arrival)
            self._buffer += data
        records: list[TrackerRecord] = []
        buffer = self._buffer
        start = used = 0
        while True:
            start = buffer.find(b"0", start)
            if start < 0 or len(buffer) - start < HEADER_LEN:
                break
            station = self._stations.get(buffer[start + 1])
            if station is None or buffer[start + 2] not in STATUS_BYTES:
                start += 1
                continue
            output_list = self.lists[station]
            end = start + output_list.length(self.fmt)
            if end > len(buffer):
                break
            record = decode_record(bytes(buffer[start:end]), output_list, self.fmt, self.units,
                                   self._time_at(self._base + start))
            if record is None:
                if not self._hunting:
                    self.stats.resyncs += 1
                    self._hunting = True
                start += 1
                continue
            self._hunting = False
            self.stats.skipped_bytes += start - used
            records.append(record)
            start = used = end
        keep_from = len(buffer) if start < 0 else start
        self.stats.skipped_bytes += max(0, keep_from - used)
        self._discard(keep_from)
        self.stats.records += len(records)
        return records

    def _discard(self, keep_from: int) -> None:
        del self._buffer[:keep_from]
        self._base += keep_from
        first = max(0, bisect_right(self._chunk_starts, self._base) - 1)
        del self._chunk_starts[:first]
        del self._chunk_times[:first]

    def _time_at(self, offset: int) -> float:
        index = bisect_right(self._chunk_starts, offset) - 1
        return self._chunk_times[max(index, 0)]

    def reset(self) -> None:
        """Forget buffered bytes (after a reconnect)."""
        self._buffer.clear()
        self._base = 0
        self._hunting = False
        self._chunk_starts.clear()
        self._chunk_times.clear()
