"""Liberty / Patriot binary framing: header checks, size field, resync after garbage."""

from __future__ import annotations

import pytest

from drivers.liberty_protocol import LibertyFramer, encode_liberty


def test_records_are_cut_by_the_size_field_and_resync_after_garbage():
    items = (8, 2, 7)
    good = [encode_liberty(s, items, b"LY" if s < 3 else b"PA", timestamp_ms=1000 * s,
                           position=(1.0 * s, -2.0, 3.5), quaternion=(0.0, 1.0, 0.0, 0.0)) for s in (1, 2, 3)]
    assert good[0][:2] == b"LY" and good[0][6:8] == (4 + 12 + 16).to_bytes(2, "little")
    broken = good[1][:-3]  # a record that lost bytes on the line
    stream = b"\x00LYgarbage" + good[0] + broken + good[1] + b"PA\x01" + good[2]
    framer = LibertyFramer(items)
    records = framer.feed(stream[:17], 1.0) + framer.feed(stream[17:], 2.0)
    assert [r.station for r in records] == [1, 2, 3]
    assert records[0].position == (1.0, -2.0, 3.5) and records[0].quaternion == (0.0, 1.0, 0.0, 0.0)
    assert records[0].timestamp == 2.0 and framer.stats.skipped_bytes > 0


def test_unknown_items_are_refused():
    with pytest.raises(ValueError, match="not supported"):
        LibertyFramer((2, 99))
