"""The gate's MBAP frame check: frames cut from a byte stream, bad headers named."""

from __future__ import annotations

import struct

from firmware_bridge.gate import FrameCheck


def frame(tid: int, pdu: bytes, protocol: int = 0, length: int | None = None) -> bytes:
    return struct.pack(">HHHB", tid, protocol, len(pdu) + 1 if length is None else length, 1) + pdu


def test_frames_are_cut_across_reads():
    check = FrameCheck()
    stream = frame(1, bytes([4, 0, 0, 0, 2])) + frame(2, bytes([3, 0, 9, 0, 1]))
    pdus, problem = check.feed(stream[:15])
    assert (pdus, problem, check.partial) == ([(1, 1, bytes([4, 0, 0, 0, 2]))], "", 3)
    pdus, problem = check.feed(stream[15:])
    assert (pdus, problem, check.partial) == ([(2, 1, bytes([3, 0, 9, 0, 1]))], "", 0)


def test_bad_headers_are_named():
    assert "protocol id 7" in FrameCheck().feed(frame(1, b"\x04\x00\x00\x00\x01", protocol=7))[1]
    assert "length 0" in FrameCheck().feed(frame(1, b"\x04\x00\x00\x00\x01", length=0))[1]
    assert "length 300" in FrameCheck().feed(frame(1, b"\x04", length=300))[1]
