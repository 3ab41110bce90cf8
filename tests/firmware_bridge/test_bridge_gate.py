"""Who may connect: allowed_clients (CIDR), max_connections and the idle timeout."""

from __future__ import annotations

import socket
import struct

from pymodbus.client import ModbusTcpClient

from tests.firmware_bridge.conftest import output, running, wait_for

READ_HEARTBEAT = struct.pack(">HHHBBHH", 1, 0, 6, 1, 4, 1, 1)  # MBAP + fc4 address 1 count 1


def _raw(port: int, source: str = "127.0.0.1") -> socket.socket:
    sock = socket.socket()
    sock.settimeout(5.0)
    sock.bind((source, 0))
    sock.connect(("127.0.0.1", port))
    return sock


def _closed_by_server(sock: socket.socket) -> bool:
    """True when the server closed the connection (EOF or reset) without answering."""
    try:
        sock.sendall(READ_HEARTBEAT)
        return sock.recv(256) == b""
    except (ConnectionResetError, BrokenPipeError):
        return True


def _served(sock: socket.socket) -> bool:
    sock.sendall(READ_HEARTBEAT)
    reply = sock.recv(256)
    return len(reply) == 11 and reply[7] == 4


def test_clients_outside_allowed_networks_are_refused():
    text = '[outputs.modbus_tcp]\nport = 0\nallowed_clients = ["127.0.0.1/32"]\n'
    with running(text) as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        outsider = _raw(port, source="127.0.0.2")
        try:
            assert _closed_by_server(outsider)
        finally:
            outsider.close()
        client = ModbusTcpClient("127.0.0.1", port=port, source_address=("127.0.0.2", 0),
                                 timeout=1, retries=0)
        try:
            client.connect()
            assert client.read_input_registers(2, count=1, device_id=1).isError()
        except Exception as exc:  # pymodbus raises ConnectionException on a closed socket
            assert "Connection" in type(exc).__name__ or "closed" in str(exc).lower(), exc
        finally:
            client.close()
        insider = _raw(port)
        try:
            assert _served(insider)
        finally:
            insider.close()
        assert server.gate.refused >= 2


def test_connections_beyond_the_limit_are_closed():
    with running("[outputs.modbus_tcp]\nport = 0\nmax_connections = 2\n") as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        first, second = _raw(port), _raw(port)
        try:
            assert _served(first) and _served(second)
            third = _raw(port)
            try:
                assert _closed_by_server(third)
            finally:
                third.close()
            first.close()
            wait_for(lambda: server.gate.active == 1, what="the slot to free")
            fourth = _raw(port)
            try:
                assert _served(fourth)
            finally:
                fourth.close()
        finally:
            first.close()
            second.close()


def test_silent_connections_are_closed():
    with running("[outputs.modbus_tcp]\nport = 0\nidle_timeout_s = 0.3\n") as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        sock = _raw(port)
        try:
            assert sock.recv(16) == b""  # the server hangs up on a client that says nothing
        finally:
            sock.close()
        wait_for(lambda: server.gate.active == 0, what="the slot to free")


def test_token_bucket_paces_requests():
    from firmware_bridge.gate import TokenBucket

    bucket = TokenBucket(rate=100.0, burst=5.0)
    waits = [bucket.take(0.0) for _ in range(7)]
    assert waits[:5] == [0.0] * 5 and waits[5] == 0.01 and waits[6] == 0.02
    assert bucket.take(1.0) == 0.0  # refilled, up to the burst
    assert TokenBucket(rate=0.0, burst=5.0).take(0.0) == 0.0  # 0: no limit
