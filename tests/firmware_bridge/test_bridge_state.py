"""The bridge's state without a network: fault latch and acknowledge, sequences, commands,
servers that cannot listen, the mirror setting."""

from __future__ import annotations

import asyncio
import socket

from pymodbus.client import ModbusTcpClient
from pymodbus.constants import ExcCodes

from appliance.estimator import OutputSpec, Result, Status
from appliance.snapshot import ApplianceState, Snapshot, SystemStatus
from drivers.base import DeviceState, DeviceStatus
from drivers.samples import DeviceKind
from firmware_bridge.bridge import Bridge
from firmware_bridge.config import ModbusConfig
from firmware_bridge.regmap import CommandResult, FaultBit, build_map
from tests.firmware_bridge.conftest import output, running, wait_for

SPEC = OutputSpec("x", "m", "float32", 0, 10, "x")


def _snapshot(tick: int, device: DeviceState = DeviceState.OK, errors: int = 0,
              latest: dict | None = None) -> Snapshot:
    system = SystemStatus(ApplianceState.RUNNING, tick, tick / 30, 30.0, 30.0, 1.0, 1.0, 0.1, 0, 0,
                          errors, (DeviceStatus("cam", "sim://", DeviceKind.CAMERA, device, tick, 0,
                                                0, "", 0.0),), ())
    return Snapshot(tick, 1.7e9 + tick, system, {}, latest or {})


def _bridge(allow_writes: bool = True) -> tuple[Bridge, list]:
    calls: list = []
    register_map = build_map({"est": ("illumination", (SPEC,))}, ("cam",),
                             ModbusConfig(allow_writes=allow_writes), {})
    return Bridge(register_map, lambda *a: calls.append(a)), calls


def _run(coroutine):
    return asyncio.run(coroutine)


def test_faults_latch_until_acknowledged():
    bridge, _ = _bridge()
    bridge.publish(_snapshot(1))
    bridge.publish(_snapshot(2, DeviceState.STALLED, errors=1))
    bridge.publish(_snapshot(3))
    assert bridge.state.faults == FaultBit.DEVICE_NOT_OK | FaultBit.ESTIMATOR_ERROR
    assert _run(bridge.action(6, 0, 9003, 1, [0] * 9100, [1])) is None
    bridge.publish(_snapshot(4))
    assert bridge.state.faults == 0
    assert bridge.state.command_result == CommandResult.DONE


def test_sequence_moves_only_with_a_new_result():
    bridge, _ = _bridge()
    first = Result({"x": 1.0})
    bridge.publish(_snapshot(10, latest={"est": first}))
    bridge.publish(_snapshot(11, latest={"est": first}))
    assert bridge.state.sequences["est"] == 10
    bridge.publish(_snapshot(12, latest={"est": Result({"x": 2.0}, Status.STALE)}))
    image = bridge.image()
    assert image[1000:1002] == [int(Status.STALE), 1000] and image[1005] == 12


def test_a_batch_with_one_bad_value_is_refused_whole():
    bridge, calls = _bridge()
    registers = [0] * 9200
    assert _run(bridge.action(16, 0, 9100, 1, registers, [0])) is None  # est.enable = 0
    assert _run(bridge.action(16, 0, 9100, 1, registers, [5])) == ExcCodes.ILLEGAL_VALUE
    assert bridge.pending()
    _run(bridge.action(3, 0, 9000, 3, registers, None))
    assert registers[9000] == CommandResult.PENDING
    bridge.publish(_snapshot(1))
    assert calls == [("enable", "est", 0)] and not bridge.pending()


def test_failed_commands_report_failed():
    register_map = build_map({"est": ("illumination", (SPEC,))}, ("cam",),
                             ModbusConfig(allow_writes=True), {})

    def refuse(*_args):
        raise KeyError("est")

    bridge = Bridge(register_map, refuse)
    _run(bridge.action(6, 0, 9100, 1, [0] * 9200, [1]))
    bridge.publish(_snapshot(1))
    assert bridge.state.command_result == CommandResult.FAILED


def test_without_mirror_holding_blocks_are_input_registers_only():
    text = "[outputs.modbus]\nmirror_holding = false\n[outputs.modbus_tcp]\nport = 0\n"
    with running(text) as appliance:
        port = wait_for(lambda: output(appliance, "ModbusTcpOutput").address, what="listening")[1]
        client = ModbusTcpClient("127.0.0.1", port=port, timeout=3)
        try:
            assert client.connect()
            assert client.read_holding_registers(0, count=2, device_id=1).exception_code == 2
            assert not client.read_input_registers(0, count=2, device_id=1).isError()
            assert not client.read_holding_registers(9000, count=3, device_id=1).isError()
        finally:
            client.close()


def test_servers_that_cannot_listen_leave_the_appliance_running(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        text = (f"[outputs.modbus_tcp]\nport = {port}\n"
                f'[outputs.modbus_rtu]\nport = "{tmp_path / "no-such-tty"}"\nparity = "N"\n'
                f'[outputs.serial]\nport = "{tmp_path / "no-such-tty"}"\n')
        with running(text) as appliance:
            executed = appliance.loop.executed
            wait_for(lambda: appliance.loop.executed > executed + 5, what="the loop to go on")
            assert not output(appliance, "ModbusTcpOutput").thread.listening.is_set()
            assert not output(appliance, "ModbusRtuOutput").thread.listening.is_set()


def test_a_device_still_opening_at_start_up_latches_no_fault():
    bridge, _ = _bridge()
    bridge.publish(_snapshot(1, DeviceState.STARTING))
    bridge.publish(_snapshot(2))
    assert bridge.state.faults == 0
