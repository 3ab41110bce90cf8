"""Malformed Modbus TCP frames from hypothesis against the running server; it keeps serving."""

from __future__ import annotations

import socket
import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymodbus.client import ModbusTcpClient

from tests.firmware_bridge.conftest import output, running, wait_for


@st.composite
def frames(draw) -> bytes:
    """Garbage, or an MBAP header with lies in it and a random PDU."""
    if draw(st.booleans()):
        return draw(st.binary(min_size=1, max_size=300))
    pdu = bytes([draw(st.integers(0, 255))]) + draw(st.binary(max_size=260))
    length = draw(st.one_of(st.just(len(pdu) + 1), st.integers(0, 65535)))
    header = struct.pack(">HHHB", draw(st.integers(0, 65535)),
                         draw(st.sampled_from([0, 0, 1, 65535])), length,
                         draw(st.sampled_from([1, 1, 0, 255, draw(st.integers(0, 255))])))
    frame = header + pdu
    cut = draw(st.integers(1, len(frame)))
    return frame[:cut] if draw(st.integers(0, 4)) == 0 else frame


class Connection:
    """A raw TCP connection that reopens when the server drops it."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.sock: socket.socket | None = None
        self.sent = 0

    def send(self, frame: bytes) -> None:
        if self.sock is None or self.sent >= 25:
            self.close()
            self.sock = socket.create_connection(("127.0.0.1", self.port), timeout=2)
            self.sock.settimeout(0.01)
            self.sent = 0
        self.sent += 1
        try:
            self.sock.sendall(frame)
            self.sock.recv(4096)
        except TimeoutError:
            pass
        except OSError:
            self.close()

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


def test_malformed_frames_never_stop_the_server():
    with running("[outputs.modbus_tcp]\nport = 0\nmax_connections = 4\n") as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        connection = Connection(port)

        @settings(max_examples=300, deadline=None, derandomize=True, database=None,
                  suppress_health_check=[HealthCheck.too_slow])
        @given(frames())
        def send(frame: bytes) -> None:
            connection.send(frame)

        try:
            send()
        finally:
            connection.close()
        wait_for(lambda: server.gate.active == 0, what="fuzz connections to close")
        client = ModbusTcpClient("127.0.0.1", port=port, timeout=3)
        try:
            assert client.connect()
            first = client.read_input_registers(0, count=3, device_id=1).registers
            wait_for(lambda: client.read_input_registers(1, count=1, device_id=1).registers[0]
                     != first[1], what="the heartbeat after the fuzz")
        finally:
            client.close()
        assert server.thread.listening.is_set()
