"""The FASTRAK record framer: the real capture, the reference byte layouts, garbage and drops."""

from __future__ import annotations

import itertools
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.fastrak_protocol import OutputList, RecordFramer, decode_record, encode_record

CAPTURE = Path(__file__).resolve().parents[3] / "shared/datasets/fastrak-capture/rawlog_first100.raw"
if not CAPTURE.exists():
    CAPTURE = Path("/work/shared/datasets/fastrak-capture/rawlog_first100.raw")


@pytest.mark.skipif(not CAPTURE.exists(), reason="real FASTRAK capture not present")
def test_real_capture_parses_to_its_known_first_record():
    data = CAPTURE.read_bytes()
    framer = RecordFramer({1: OutputList((0, 2, 0, 0, 11, 1))}, "ascii", "cm")
    records = framer.feed(data[:1000], 1.0) + framer.feed(data[1000:], 2.0)
    assert len(records) == len(data) // 57 == 100
    first = records[0]
    assert first.station == 1 and first.status == " " and first.units == "cm"
    assert first.position == pytest.approx((-24.74, 14.23, 16.78))
    assert first.quaternion == pytest.approx((0.5225, -0.7601, -0.2656, 0.2805))
    assert framer.stats.skipped_bytes == 0


def test_reference_binary_layouts():
    # shared/reference/fastrak-protocol.md 4c and 4d
    euler = bytes.fromhex("303120 00002041 0000B0C0 00005040 0000B442 00000000 000034C2 0D0A"
                          .replace(" ", ""))
    record = decode_record(euler, OutputList((2, 4, 1)), "binary", "in", 0.0)
    assert record is not None
    assert record.position == (10.0, -5.5, 3.25) and record.euler_deg == (90.0, 0.0, -45.0)
    quat = bytes.fromhex("303220" + "0000803F" "00000040" "00004040" "0000803F" + "00000000" * 3 + "20")
    record = decode_record(quat, OutputList((2, 11, 0)), "binary", "in", 0.0)
    assert record is not None and record.station == 2
    assert record.position == (1.0, 2.0, 3.0) and record.quaternion == (1.0, 0.0, 0.0, 0.0)
    assert encode_record(1, OutputList((2, 4, 1)), "binary", position=(10, -5.5, 3.25),
                         euler_deg=(90, 0, -45)) == euler


def test_ascii_fields_that_touch():
    line = b"02   20.40 -61.06  30.01-150.70 -42.08 156.93\r\n"
    record = decode_record(line, OutputList((2, 4, 1)), "ascii", "in", 0.0)
    assert record is not None
    assert record.position == (20.40, -61.06, 30.01) and record.euler_deg == (-150.70, -42.08, 156.93)


def test_binary_records_containing_cr_lf_are_not_split():
    x = struct.unpack("<f", b"\r\n\x20\x41")[0]  # 10.0024538 in
    output_list = OutputList((2, 11, 1))
    records = [encode_record(s, output_list, "binary", position=(x, x, -x)) for s in (1, 2, 3, 4)]
    assert all(b"\r\n" in r[:-2] for r in records)
    framer = RecordFramer({s: output_list for s in (1, 2, 3, 4)}, "binary", "in")
    out = framer.feed(b"".join(records), 5.0)
    assert [r.station for r in out] == [1, 2, 3, 4]
    assert all(r.position == (x, x, -x) for r in out)
    assert framer.stats.resyncs == 0


def test_header_time_is_the_arrival_of_the_chunk_with_the_header():
    output_list = OutputList((2, 11, 1))
    record = encode_record(1, output_list, "binary", position=(1, 2, 3))
    framer = RecordFramer({1: output_list}, "binary", "cm")
    assert framer.feed(record[:5], 10.0) == []
    out = framer.feed(record[5:] + record[:2], 11.0) + framer.feed(record[2:], 12.0)
    assert [r.timestamp for r in out] == [10.0, 11.0]


def _stream(seed: int, fmt: str, count: int) -> tuple[list[bytes], list[tuple], OutputList]:
    rng = np.random.default_rng(seed)
    output_list = OutputList((2, 11, 1))
    chunks, truth = [], []
    for k in range(count):
        station = k % 4 + 1
        position = tuple(float(v) for v in np.round(rng.uniform(-90, 90, 3), 2))
        q = rng.normal(size=4)
        quaternion = tuple(float(v) for v in np.round(q / np.linalg.norm(q), 4))
        chunks.append(encode_record(station, output_list, fmt, position=position, quaternion=quaternion))
        truth.append((station, position, quaternion))
    return chunks, truth, output_list


def _same(record, expected) -> bool:
    station, position, quaternion = expected
    return (record.station == station and np.allclose(record.position, position, atol=1e-4)
            and np.allclose(record.quaternion, quaternion, atol=1e-4))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), fmt=st.sampled_from(["ascii", "binary"]),
       damage=st.lists(st.tuples(st.integers(0, 23), st.sampled_from(["garbage", "drop"]),
                                 st.binary(min_size=1, max_size=40), st.integers(0, 60)), max_size=6),
       cuts=st.lists(st.integers(1, 200), max_size=20))
def test_framer_recovers_every_intact_record_after_garbage_and_drops(seed, fmt, damage, cuts):
    chunks, truth, output_list = _stream(seed, fmt, 24)
    intact = [True] * len(chunks)
    garbage_before: dict[int, bytes] = {}
    for index, kind, junk, position in damage:
        if kind == "garbage":
            garbage_before[index] = garbage_before.get(index, b"") + junk
        else:
            record = chunks[index]
            at = position % len(record)
            chunks[index] = record[:at] + record[at + 1:]
            intact[index] = False
    stream = b"".join(garbage_before.get(i, b"") + c for i, c in enumerate(chunks))
    framer = RecordFramer({s: output_list for s in (1, 2, 3, 4)}, fmt, "cm")
    out, start = [], 0
    for cut in [*sorted(set(cuts)), len(stream)]:
        out += framer.feed(stream[start:cut], float(cut))
        start = max(start, cut)
    # nothing invented: every record out is one that was sent, in order
    matched, cursor = [], 0
    for record in out:
        while cursor < len(truth) and not _same(record, truth[cursor]):
            cursor += 1
        assert cursor < len(truth), f"framer produced a record that was never sent: {record}"
        matched.append(cursor)
        cursor += 1
    # nothing lost: every undamaged record came out
    assert {i for i, ok in enumerate(intact) if ok} <= set(matched)


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(stream=st.binary(max_size=400), fmt=st.sampled_from(["ascii", "binary"]),
       items=st.sampled_from([(2, 11, 1), (2, 4, 1), (52, 61, 1), (2, 0, 16)]),
       cuts=st.lists(st.integers(0, 400), max_size=12))
def test_framer_takes_any_bytes_in_any_pieces(stream, fmt, items, cuts):
    """Arbitrary bytes: no exception, every byte counted once (a record or skipped or still
    buffered), the buffer never holds more than one record, every record is plausible."""
    output_list = OutputList(items)
    framer = RecordFramer({s: output_list for s in (1, 2, 3, 4)}, fmt, "cm")
    points = sorted({c % (len(stream) + 1) for c in cuts} | {0, len(stream)})
    records = []
    for a, b in itertools.pairwise(points):
        records += framer.feed(stream[a:b], float(b))
        assert len(framer._buffer) < output_list.length(fmt) + 3
    used = framer.stats.skipped_bytes + len(records) * output_list.length(fmt) + len(framer._buffer)
    assert used == len(stream) and framer.stats.records == len(records)
    assert all(r.station in (1, 2, 3, 4) and all(abs(v) <= 2000.0 for v in r.position)
               for r in records)
