"""Test estimators end to end: a whole-block read never mixes two ticks (every value of a counting
estimator is the tick), and commands an estimator declares reach it in the loop thread."""

from __future__ import annotations

import struct
import threading

from pymodbus.client import ModbusTcpClient

from appliance import estimator as estimator_module
from appliance.estimator import CommandSpec, Estimator, OutputSpec, Result
from tests.firmware_bridge.conftest import output, running, wait_for

FIELDS = 40  # 40 float32 + header = 86 registers in one request


class Counter(Estimator):
    """Every output equals the number of steps run (= loop ticks at the loop's rate)."""

    type_name = "counter"
    outputs = tuple(OutputSpec(f"v{i}", "", "float32", 0, 2**24, "count") for i in range(FIELDS))

    def __init__(self, params, context) -> None:
        super().__init__(params, context)
        self.count = 0

    def _estimate(self, inputs, now):
        self.count += 1
        return Result({spec.name: float(self.count) for spec in self.outputs})


CONFIG = """
[loop]
rate_hz = 100.0
[estimators.counter]
[outputs.modbus_tcp]
port = 0
"""


def test_block_reads_are_atomic(monkeypatch):
    monkeypatch.setitem(estimator_module.ESTIMATORS, "counter", (__name__, "Counter"))
    with running(CONFIG, estimators="") as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        base = server.bridge.map.block("counter").base
        client = ModbusTcpClient("127.0.0.1", port=port, timeout=3)
        assert client.connect()
        try:
            seen = set()
            for _ in range(300):
                registers = client.read_input_registers(base, count=6 + 2 * FIELDS,
                                                       device_id=1).registers
                values = struct.unpack(f">{FIELDS}f", struct.pack(f">{2 * FIELDS}H", *registers[6:]))
                assert len(set(values)) == 1, values
                assert int(values[0]) % 65536 == registers[5]  # the sequence names the tick
                seen.add(registers[5])
            assert len(seen) > 3
        finally:
            client.close()


class Commanded(Estimator):
    """Declares two commands and records what it is told, and in which thread."""

    type_name = "commanded"
    outputs = (OutputSpec("x", "", "uint16", 0, 10, "x"),)
    commands = (CommandSpec("reset_origin", 1, 1, "reset the origin"),
                CommandSpec("capture_frames", 1, 100, "capture this many frames"))
    received: list = []

    def _estimate(self, inputs, now):
        return Result({"x": 1})

    def command(self, name, value):
        self.received.append((name, value, threading.current_thread().name))


def test_declared_estimator_commands_reach_the_estimator_in_the_loop_thread(monkeypatch):
    monkeypatch.setitem(estimator_module.ESTIMATORS, "commanded", (__name__, "Commanded"))
    Commanded.received = []
    text = "[estimators.cmd]\ntype = \"commanded\"\n[outputs.modbus]\nallow_writes = true\n" \
           "[outputs.modbus_tcp]\nport = 0\n"
    with running(text, estimators="") as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        at = 9000 + server.bridge.map.block("cmd").base // 10
        client = ModbusTcpClient("127.0.0.1", port=port, timeout=3)
        assert client.connect()
        try:
            assert client.write_register(at + 2, 101, device_id=1).exception_code == 3
            assert client.write_registers(at + 1, [1, 0], device_id=1).exception_code == 3
            assert not client.write_registers(at + 1, [1, 25], device_id=1).isError()
            wait_for(lambda: len(Commanded.received) == 2, what="the commands to run")
        finally:
            client.close()
    assert Commanded.received == [("reset_origin", 1, "test-loop"), ("capture_frames", 25, "test-loop")]
