"""Polhemus Liberty / Patriot binary record framing (reference: fastrak-protocol.md section 8).

An 8-byte header: preamble ``LY`` (Liberty), ``PA`` (Patriot) or ``LU`` (Liberty Latus), the
station as a binary byte, the command that produced the record, an error byte, a reserved byte
and the payload size (uint16, little-endian); then the payload, laid out by the ``O*`` output
list. The framer checks the preamble, the station, that the size field equals the size the
output list implies, the CR LF terminator when the list ends with one, and that the next record's
preamble follows (there is no checksum); it drops one byte and hunts again on any mismatch.
Not checked against hardware: item sizes for 8-10 and the quaternion order (taken as w, x, y, z) follow VRPN's
reading, as the reference notes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from drivers.fastrak_protocol import FramerStats
from drivers.samples import TrackerRecord

PREAMBLES = (b"LY", b"PA", b"LU")
HEADER = struct.Struct("<2sBBBBH")
# item -> (name, struct format)
ITEMS: dict[int, tuple[str, str]] = {
    0: ("space", "1s"), 1: ("crlf", "2s"), 2: ("position", "3f"), 4: ("euler", "3f"),
    7: ("quaternion", "4f"), 8: ("timestamp_ms", "I"), 9: ("frame", "I"), 10: ("stylus", "i"),
}


def payload_format(items: tuple[int, ...]) -> struct.Struct:
    unknown = [i for i in items if i not in ITEMS]
    if unknown:
        raise ValueError(f"Liberty output list items {unknown} are not supported; known: {sorted(ITEMS)}")
    return struct.Struct("<" + "".join(ITEMS[i][1] for i in items))


def encode_liberty(station: int, items: tuple[int, ...], preamble: bytes = b"LY", **values: object) -> bytes:
    """Bytes of one record (for tests and emulators); ``values`` by item name."""
    fmt = payload_format(items)
    flat: list[object] = []
    for item in items:
        name, code = ITEMS[item]
        default: object = {"space": b" ", "crlf": b"\r\n", "quaternion": (1.0, 0.0, 0.0, 0.0)}.get(
            name, (0.0, 0.0, 0.0) if code == "3f" else 0)
        value = values.get(name, default)
        flat.extend(value if isinstance(value, tuple | list) else [value])
    return HEADER.pack(preamble, station, ord("P"), 0, 0, fmt.size) + fmt.pack(*flat)


@dataclass
class LibertyFramer:
    """Byte stream -> TrackerRecords for an ``O*`` list of ``items``; positions in ``units``."""

    items: tuple[int, ...] = (2, 7)
    units: str = "cm"
    max_station: int = 16
    stats: FramerStats = field(default_factory=FramerStats)

    def __post_init__(self) -> None:
        self._payload = payload_format(self.items)
        self._buffer = bytearray()

    def feed(self, data: bytes, arrival: float) -> list[TrackerRecord]:
        buffer = self._buffer
        buffer += data
        records, start, used = [], 0, 0
        while len(buffer) - start >= HEADER.size:
            preamble, station, _, error, _, size = HEADER.unpack_from(buffer, start)
            bad = preamble not in PREAMBLES or not 1 <= station <= self.max_station
            if bad or size != self._payload.size:
                start += 1
                self.stats.resyncs += start - 1 == used
                continue
            end = start + HEADER.size + size
            if end > len(buffer):
                break
            if not self._plausible_end(buffer, end):
                start += 1
                self.stats.resyncs += start - 1 == used
                continue
            values = self._payload.unpack_from(buffer, start + HEADER.size)
            record = self._record(station, error, values, arrival)
            if record.quaternion is not None and abs(sum(v * v for v in record.quaternion) - 1.0) > 0.04:
                start += 1
                continue
            records.append(record)
            self.stats.skipped_bytes += start - used
            start = used = end
        keep_from = start
        self.stats.skipped_bytes += max(0, keep_from - used)
        del buffer[:keep_from]
        self.stats.records += len(records)
        return records

    def _plausible_end(self, buffer: bytearray, end: int) -> bool:
        """No checksum: the list's terminator when it has one, and the next record's preamble
        when more bytes have arrived, must be where the size field says."""
        if self.items[-1] == 1 and buffer[end - 2:end] != b"\r\n":
            return False
        return len(buffer) < end + 2 or bytes(buffer[end:end + 2]) in PREAMBLES

    def _record(self, station: int, error: int, values: tuple, arrival: float) -> TrackerRecord:
        fields, k = {}, 0
        for item in self.items:
            name, code = ITEMS[item]
            count = int(code[:-1]) if code[:-1].isdigit() and code[-1] == "f" else 1
            fields[name] = values[k:k + count]
            k += count
        position = fields.get("position", (float("nan"),) * 3)
        quaternion = fields.get("quaternion")
        euler = fields.get("euler")
        return TrackerRecord(station, tuple(position), arrival,
                             quaternion=tuple(quaternion) if quaternion else None,
                             euler_deg=tuple(euler) if euler else None,
                             status=" " if error == 0 else chr(error), units=self.units)
