"""A whole-block read never mixes two ticks: every value of a counting estimator is the tick."""

from __future__ import annotations

import struct

from pymodbus.client import ModbusTcpClient

from appliance import estimator as estimator_module
from appliance.estimator import Estimator, OutputSpec, Result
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
