"""Hostile Modbus TCP clients, with raw sockets: pipelined requests, replies by the standard,
bursts, idle and dribbling connections. Every request gets exactly one reply, in order; no
client stalls or locks out another."""

from __future__ import annotations

import socket
import struct
import time

import pytest

from tests.firmware_bridge.conftest import output, running, wait_for

REFUSED_AT, REJECTED_AT = 7, 26  # system block: modbus_refused, commands_rejected (uint32)


def request(tid: int, pdu: bytes, unit: int = 1) -> bytes:
    return struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu


def read(tid: int, address: int = 0, count: int = 3, function: int = 4) -> bytes:
    return request(tid, struct.pack(">BHH", function, address, count))


def connect(port: int, source: str = "127.0.0.1") -> socket.socket:
    sock = socket.socket()
    sock.settimeout(10.0)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.bind((source, 0))
    sock.connect(("127.0.0.1", port))
    return sock


def replies(sock: socket.socket, count: int) -> list[tuple[int, bytes]]:
    """``count`` reply frames as (transaction id, PDU), cut by their MBAP lengths."""
    buffer, frames = b"", []
    while len(frames) < count:
        chunk = sock.recv(65536)
        assert chunk, f"connection closed after {len(frames)} of {count} replies"
        buffer += chunk
        while len(buffer) >= 6 and len(buffer) >= 6 + struct.unpack(">H", buffer[4:6])[0]:
            size = 6 + struct.unpack(">H", buffer[4:6])[0]
            frames.append((struct.unpack(">H", buffer[:2])[0], buffer[7:size]))
            buffer = buffer[size:]
    assert buffer == b"", "more replies than requests"
    return frames


def closed(sock: socket.socket) -> bool:
    try:
        return sock.recv(4096) == b""
    except (ConnectionResetError, BrokenPipeError):
        return True


def register(sock: socket.socket, address: int, count: int = 1) -> list[int]:
    sock.sendall(read(65000, address, count))
    _, pdu = replies(sock, 1)[0]
    assert pdu[0] == 4, pdu
    return list(struct.unpack(f">{count}H", pdu[2:]))


@pytest.fixture(scope="module")
def unthrottled():
    """A server without request rates (the pipelining tests send hundreds of requests)."""
    text = "[outputs.modbus_tcp]\nport = 0\nmax_requests_per_s = 0\nmax_total_requests_per_s = 0\n"
    with running(text) as appliance:
        server = output(appliance, "ModbusTcpOutput")
        yield server, wait_for(lambda: server.address, what="listening")[1]


@pytest.mark.parametrize("count", [1, 2, 10, 50, 200])
def test_pipelined_requests_get_one_reply_each_in_order(unthrottled, count):
    _, port = unthrottled
    with connect(port) as sock:
        sock.sendall(b"".join(read(tid, address=tid % 3, count=1 + tid % 4)
                              for tid in range(1, count + 1)))
        answers = replies(sock, count)
    assert [tid for tid, _ in answers] == list(range(1, count + 1))
    for tid, pdu in answers:
        assert pdu[0] == 4 and pdu[1] == 2 * (1 + tid % 4), (tid, pdu)


def test_requests_split_at_every_byte_are_answered(unthrottled):
    _, port = unthrottled
    stream = read(1) + read(2, function=3) + read(3, address=9000)
    with connect(port) as sock:
        for cut in range(1, len(stream)):
            sock.sendall(stream[:cut])
            time.sleep(0.002)  # let the pieces arrive as separate segments
            sock.sendall(stream[cut:])
            answers = replies(sock, 3)
            assert [tid for tid, _ in answers] == [1, 2, 3], cut
            assert [pdu[0] for _, pdu in answers] == [4, 3, 0x84], cut  # 9000: holding only
        for byte in stream:  # one byte per segment
            sock.sendall(bytes([byte]))
        assert [tid for tid, _ in replies(sock, 3)] == [1, 2, 3]


def test_replies_follow_the_standard(unthrottled):
    server, port = unthrottled
    malformed = server.gate.malformed
    cases = [
        (struct.pack(">BHH", 4, 0, 0), (0x84, 3)),  # count 0
        (struct.pack(">BHH", 3, 0, 126), (0x83, 3)),  # count over 125
        (struct.pack(">BHH", 0x41, 0, 1), (0xC1, 1)),  # no such function
        (struct.pack(">BHH", 0x84, 0, 1), (0x84, 1)),  # an exception code sent as a request
        (struct.pack(">BHH", 0xFF, 0, 1), (0xFF, 1)),
        (struct.pack(">BHHH", 4, 0, 1, 0), (0x84, 3)),  # trailing bytes inside the length
        (struct.pack(">BHHB", 16, 9010, 1, 2) + b"\x00", (0x90, 3)),  # byte count says 2
        (bytes([4]), (0x84, 3)),  # body missing
    ]
    with connect(port) as sock:
        sock.sendall(b"".join(request(tid, pdu) for tid, (pdu, _) in enumerate(cases, 1)))
        answers = replies(sock, len(cases))
        for (tid, pdu), (sent, (function, code)) in zip(answers, cases, strict=True):
            assert pdu == bytes([function, code]), (tid, sent.hex())
        assert register(sock, 0) == [1]  # still served: map_version
    assert server.gate.malformed == malformed + len(cases)


def test_writes_while_writes_are_off_are_refused_and_counted(unthrottled):
    server, port = unthrottled
    fc21 = bytes([21, 7, 6, 0, 1, 0, 0, 0, 1, 0x12, 0x34])  # write file record, one register
    with connect(port) as sock:
        before = server.bridge.rejected  # the register may lag it by a tick
        sock.sendall(request(1, fc21) + request(2, struct.pack(">BHH", 6, 9010, 0))
                     + request(3, struct.pack(">BHHB", 16, 100, 1, 2) + b"\x00\x01")
                     + request(4, struct.pack(">BHH", 5, 0, 0xFF00)))
        answers = [pdu for _, pdu in replies(sock, 4)]
        assert answers == [bytes([0x95, 1]), bytes([0x86, 2]), bytes([0x90, 2]), bytes([0x85, 1])]
        wait_for(lambda: register(sock, REJECTED_AT, 2) == [0, before + 4],
                 what="commands_rejected to count four refused writes")


def test_a_burst_that_leaves_stalls_no_one_and_frees_its_slot():
    text = "[outputs.modbus_tcp]\nport = 0\nmax_connections = 3\n"
    with running(text) as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        with connect(port, "127.0.0.3") as poller:
            assert register(poller, 0)
            burst = connect(port, "127.0.0.2")
            burst.sendall(b"".join(read(tid % 65536) for tid in range(6000)))  # 72 KB
            burst.close()  # leaves; at 100 requests/s its queue alone would take a minute
            for _ in range(20):  # the poller is answered meanwhile
                assert register(poller, 0)
            wait_for(lambda: server.gate.active == 1, what="the burst's slot to free")
            with connect(port, "127.0.0.4") as fresh:
                assert register(fresh, 0)
        assert server.gate.throttled > 0


def test_idle_connections_make_room_and_refusals_are_counted():
    text = ('[outputs.modbus_tcp]\nport = 0\nmax_connections = 3\nidle_timeout_s = 0\n'
            'allowed_clients = ["127.0.0.0/30"]\n')
    with running(text) as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        idle = [connect(port, "127.0.0.2") for _ in range(3)]
        try:
            wait_for(lambda: server.gate.active == 3, what="three idle connections")
            time.sleep(0.5)  # older than gate.SILENT_GRACE_S: evictable, never having asked
            with connect(port) as fresh:
                assert register(fresh, 0)  # served: the idle-longest connection made room
                assert closed(idle[0])
                assert server.gate.evicted == 1
                with connect(port, "127.0.0.9") as outsider:
                    assert closed(outsider)
                wait_for(lambda: register(fresh, REFUSED_AT)[0] >= 1,
                         what="modbus_refused to count the outsider")
        finally:
            for sock in idle:
                sock.close()


def test_a_frame_dribbled_byte_by_byte_is_cut_off():
    with running("[outputs.modbus_tcp]\nport = 0\n") as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        with connect(port) as sock:
            frame = read(1)
            for byte in frame[:-1]:
                try:
                    sock.sendall(bytes([byte]))
                except (BrokenPipeError, ConnectionResetError):
                    break
                time.sleep(0.3)  # a byte every 0.3 s: the frame would take 3.3 s
            else:
                pytest.fail("the server waited for the whole dribbled frame")
            assert closed(sock)
        assert server.gate.malformed >= 1
        wait_for(lambda: server.gate.active == 0, what="the slot to free")


def test_clients_at_work_are_never_evicted():
    text = "[outputs.modbus_tcp]\nport = 0\nmax_connections = 2\nidle_timeout_s = 0\n"
    with running(text) as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        with connect(port, "127.0.0.2") as poller, connect(port, "127.0.0.3") as silent:
            assert register(poller, 0)
            time.sleep(0.5)
            with connect(port, "127.0.0.4") as newcomer:
                assert register(newcomer, 0) and register(poller, 0)
                assert closed(silent)  # the one that never asked made room
                with connect(port, "127.0.0.5") as third:
                    assert closed(third)  # both connections at work: refused
                assert register(poller, 0) and register(newcomer, 0)
        assert server.gate.evicted == 1 and server.gate.refused == 1


def test_bad_frames_log_one_line_each_without_dumps(unthrottled, caplog):
    _, port = unthrottled
    caplog.set_level("DEBUG")
    bad = [struct.pack(">BHH", 0x80 + n, 0, 1) for n in range(0, 128, 9)]
    bad += [bytes([3]), struct.pack(">BHHH", 4, 0, 1, 0xBEEF), struct.pack(">BHH", 0x41, 0, 1)]
    with connect(port) as sock:
        sock.sendall(b"".join(request(tid, pdu) for tid, pdu in enumerate(bad, 1)))
        assert len(replies(sock, len(bad))) == len(bad)
    texts = [r.getMessage() for r in caplog.records if r.levelno >= 30]
    assert texts and all("malformed frame" in t for t in texts)
    assert not [r for r in caplog.records if r.name.startswith("pymodbus") and r.levelno >= 30]
    assert all("\n" not in t and "beef" not in t.lower() for t in texts)
