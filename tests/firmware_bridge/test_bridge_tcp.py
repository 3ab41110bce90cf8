"""Modbus TCP end to end: the daemon on a simulated camera, read by a real pymodbus client."""

from __future__ import annotations

import math

from pymodbus.client import ModbusTcpClient

from appliance.estimator import Status
from firmware_bridge.regmap import map_for_info
from tests.firmware_bridge.conftest import floats, output, running, wait_for

ILLEGAL_FUNCTION, ILLEGAL_ADDRESS, ILLEGAL_VALUE = 1, 2, 3


def _client(port: int) -> ModbusTcpClient:
    client = ModbusTcpClient("127.0.0.1", port=port, timeout=3, retries=1)
    assert client.connect()
    return client


def test_heartbeat_and_block_change_between_reads(tcp_appliance):
    _, port = tcp_appliance
    client = _client(port)
    try:
        first = client.read_input_registers(0, count=4, device_id=1).registers
        wait_for(lambda: client.read_input_registers(1, count=1, device_id=1).registers[0]
                 != first[1], what="heartbeat to move")
        assert first[0] == 1  # map version
        block = wait_for(lambda: (r := client.read_input_registers(100, count=16, device_id=1)
                                  .registers) and r[0] == Status.VALID and r, what="a valid result")
        means = floats(block[6:12])
        assert all(0 < m < 255 for m in means)
        later = wait_for(lambda: (r := client.read_input_registers(100, count=16, device_id=1)
                                  .registers)[5] != block[5] and r, what="the block sequence to move")
        assert floats(later[6:12]) != means  # the box moves and the brightness swings
        assert later[14:16] != block[14:16]  # frame_sequence (uint32)
    finally:
        client.close()


def test_holding_registers_mirror_input_registers(tcp_appliance):
    _, port = tcp_appliance
    client = _client(port)
    try:
        for _ in range(5):  # same tick for both reads, or retry
            held = client.read_holding_registers(100, count=16, device_id=1).registers
            read = client.read_input_registers(100, count=16, device_id=1).registers
            if held[5] == read[5]:
                break
        assert held == read
        assert client.read_holding_registers(0, count=1, device_id=1).registers == [1]
    finally:
        client.close()


def test_addresses_outside_blocks_are_illegal(tcp_appliance):
    appliance, port = tcp_appliance
    register_map = map_for_info(appliance.info, None)
    client = _client(port)
    try:
        for block in register_map.blocks:
            end = block.base + block.size
            assert not client.read_input_registers(block.base, count=block.size, device_id=1).isError()
            assert not client.read_input_registers(end - 1, count=1, device_id=1).isError()
            for start, count in ((end, 1), (end - 1, 2), (block.base - 1, 2) if block.base else (end, 2)):
                reply = client.read_input_registers(start, count=count, device_id=1)
                assert reply.isError() and reply.exception_code == ILLEGAL_ADDRESS, (start, count)
        reply = client.read_input_registers(9000, count=1, device_id=1)  # commands: holding only
        assert reply.exception_code == ILLEGAL_ADDRESS
        assert client.read_coils(0, count=1, device_id=1).exception_code == ILLEGAL_FUNCTION
        assert client.read_input_registers(60000, count=1, device_id=1).exception_code == ILLEGAL_ADDRESS
    finally:
        client.close()


def test_writes_are_refused_when_off(tcp_appliance):
    appliance, port = tcp_appliance
    client = _client(port)
    try:
        for address in (9010, 9003, 100, 0):
            reply = client.write_register(address, 0 if address == 9010 else 1, device_id=1)
            assert reply.isError() and reply.exception_code == ILLEGAL_ADDRESS, address
        assert client.read_holding_registers(9010, count=1, device_id=1).registers == [1]
        assert appliance.loop.runners[0].enabled
    finally:
        client.close()


def test_commands_when_writes_are_on():
    text = "[outputs.modbus]\nallow_writes = true\n[outputs.modbus_tcp]\nport = 0\n"
    with running(text) as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        client = _client(port)
        try:
            reply = client.write_register(9010, 2, device_id=1)
            assert reply.isError() and reply.exception_code == ILLEGAL_VALUE
            reply = client.write_registers(9003, [1] * 8, device_id=1)  # runs into a gap
            assert reply.isError() and reply.exception_code == ILLEGAL_ADDRESS
            assert client.read_holding_registers(9000, count=3, device_id=1).registers == [0, 0, 0]
            assert appliance.loop.runners[0].enabled
            assert not client.write_register(9010, 0, device_id=1).isError()
            wait_for(lambda: client.read_input_registers(100, count=1, device_id=1).registers[0]
                     == Status.DISABLED, what="the estimator to read disabled")
            block = client.read_input_registers(100, count=16, device_id=1).registers
            assert all(math.isnan(v) for v in floats(block[6:14]))
            assert client.read_holding_registers(9000, count=3, device_id=1).registers == [1, 1, 9010]
            assert client.read_holding_registers(9010, count=1, device_id=1).registers == [0]
            assert not appliance.loop.runners[0].enabled
            assert not client.write_register(9010, 1, device_id=1).isError()
            wait_for(lambda: client.read_input_registers(100, count=1, device_id=1).registers[0]
                     == Status.VALID, what="the estimator to run again")
            assert not client.write_register(9003, 1, device_id=1).isError()
            wait_for(lambda: client.read_holding_registers(9001, count=1, device_id=1).registers[0] == 3,
                     what="three commands done")
        finally:
            client.close()


def test_other_unit_ids_get_an_exception(tcp_appliance):
    _, port = tcp_appliance
    client = _client(port)
    try:
        reply = client.read_input_registers(0, count=1, device_id=7)
        assert reply.isError() and reply.exception_code == 0x0B  # gateway target did not respond
        assert not client.read_input_registers(0, count=1, device_id=1).isError()
    finally:
        client.close()


def test_an_estimator_configured_off_reads_disabled():
    text = ('[estimators.spare]\ntype = "scene_stats"\ncamera = "cam"\nenabled = false\n'
            "[outputs.modbus_tcp]\nport = 0\n")
    with running(text) as appliance:
        port = wait_for(lambda: output(appliance, "ModbusTcpOutput").address, what="listening")[1]
        client = _client(port)
        try:
            assert client.read_input_registers(200, count=1, device_id=1).registers == [Status.DISABLED]
            assert client.read_holding_registers(9020, count=1, device_id=1).registers == [0]
        finally:
            client.close()
