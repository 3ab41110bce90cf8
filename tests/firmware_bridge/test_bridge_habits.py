"""What PLC integrators expect: unit id 255 and a configured set, device identification (43/14),
byte-swapped word orders, and a consistent read of several blocks (command.freeze)."""

from __future__ import annotations

import time

import pytest
from pymodbus.client import ModbusTcpClient

from appliance import __version__
from appliance.outputs.state import Value
from firmware_bridge.decode import decode_block, value
from firmware_bridge.encode import words
from firmware_bridge.regmap import FREEZE_ADDRESS, Field, map_for_info
from tests.firmware_bridge.conftest import output, running, wait_for

GATEWAY_NO_RESPONSE = 0x0B


def _client(port: int) -> ModbusTcpClient:
    client = ModbusTcpClient("127.0.0.1", port=port, timeout=3, retries=1)
    assert client.connect()
    return client


def test_unit_255_is_answered_by_default_and_the_set_is_configurable():
    for text, answered, refused in (("", (1, 255), (7,)),
                                    ("unit_ids = [17, 42]\n", (1, 17, 42), (255, 7))):
        with running(f"[outputs.modbus_tcp]\nport = 0\n{text}") as appliance:
            port = wait_for(lambda a=appliance: output(a, "ModbusTcpOutput").address, what="listening")[1]
            client = _client(port)
            try:
                for unit in answered:
                    reply = client.read_input_registers(0, count=1, device_id=unit)
                    assert not reply.isError() and reply.registers == [1], unit
                    assert reply.dev_id == unit  # the reply carries the unit id asked
                for unit in refused:
                    reply = client.read_input_registers(0, count=1, device_id=unit)
                    assert reply.isError() and reply.exception_code == GATEWAY_NO_RESPONSE, unit
            finally:
                client.close()


def test_device_identification_function_43_14(tcp_appliance):
    _, port = tcp_appliance
    client = _client(port)
    try:
        reply = client.read_device_information(read_code=1, object_id=0, device_id=1)
        assert not reply.isError()
        assert reply.information[0] == b"fieldsense"  # VendorName
        assert reply.information[1] == b"FS"  # ProductCode
        assert reply.information[2] == __version__.encode()  # MajorMinorRevision
        assert reply.conformity == 0x82  # regular objects (4-6), individual access; no extended
        regular = client.read_device_information(read_code=2, object_id=0, device_id=1)
        assert regular.information[6] == b"bridge-test"  # UserApplicationName: the site
        one = client.read_device_information(read_code=4, object_id=4, device_id=1)
        assert one.information == {4: b"fieldsense perception appliance"}  # ProductName
    finally:
        client.close()


@pytest.mark.parametrize(("order", "expected"), [
    ("ABCD", [0x3F80, 0x0000]), ("CDAB", [0x0000, 0x3F80]),
    ("BADC", [0x803F, 0x0000]), ("DCBA", [0x0000, 0x803F])])
def test_word_orders_place_the_four_bytes(order, expected):
    assert words(1.0, "float32", order) == expected
    as_float = Field(Value("x", "float32", "", 0, 1, "", "k"), 0)
    assert value(as_float, expected, order) == 1.0
    as_int = Field(Value("n", "int32", "", -1e9, 1e9, "", "k"), 0)
    assert value(as_int, words(-123456, "int32", order), order) == -123456
    assert words(0x1234, "uint16", order) == [0x1234]  # 16-bit values are never swapped


def test_a_byte_swapped_map_reads_back_through_a_client():
    with running('[outputs.modbus]\nword_order = "DCBA"\n[outputs.modbus_tcp]\nport = 0\n') as appliance:
        port = wait_for(lambda: output(appliance, "ModbusTcpOutput").address, what="listening")[1]
        register_map = map_for_info(appliance.info, appliance.config.outputs["modbus"])
        block = register_map.block("scene_stats")
        client = _client(port)
        try:
            values = wait_for(lambda: (v := decode_block(block, client.read_input_registers(
                block.base, count=block.size, device_id=1).registers, "DCBA")) and
                v["scene_stats.status"] == 1 and v, what="a valid block")
            system = decode_block(register_map.blocks[0], client.read_input_registers(
                0, count=register_map.blocks[0].size, device_id=1).registers, "DCBA")
        finally:
            client.close()
    assert 0 < values["scene_stats.mean_r"] < 255
    assert 25 < system["system.target_rate"] < 35  # 30 Hz, once swapped back


def test_freeze_gives_one_connection_a_consistent_view_of_every_block(tcp_appliance):
    appliance, port = tcp_appliance
    frozen, other = _client(port), _client(port)
    try:
        assert frozen.write_register(FREEZE_ADDRESS, 1, device_id=1).isError() is False
        assert frozen.read_holding_registers(FREEZE_ADDRESS, count=1, device_id=1).registers == [1]
        beat = frozen.read_input_registers(1, count=1, device_id=1).registers[0]
        stats = frozen.read_input_registers(100, count=6, device_id=1).registers
        wait_for(lambda: other.read_input_registers(1, count=1, device_id=1).registers[0] != beat,
                 what="the other connection's heartbeat to move")
        time.sleep(0.2)  # ticks pass; the frozen view must not follow them
        assert frozen.read_input_registers(1, count=1, device_id=1).registers[0] == beat
        assert frozen.read_input_registers(100, count=6, device_id=1).registers == stats
        assert (beat - stats[5]) % 65536 < 30  # the block's last result, from before the freeze
        assert other.read_holding_registers(FREEZE_ADDRESS, count=1, device_id=1).registers == [0]
        assert frozen.write_register(FREEZE_ADDRESS, 0, device_id=1).isError() is False
        wait_for(lambda: frozen.read_input_registers(1, count=1, device_id=1).registers[0] != beat,
                 what="the view to follow the ticks again")
        assert frozen.write_register(FREEZE_ADDRESS, 2, device_id=1).exception_code == 3
        assert frozen.write_register(9003, 1, device_id=1).isError()  # writes stay off
    finally:
        frozen.close()
        other.close()
    assert appliance.loop.executed > 0
