"""Modbus RTU through a socat pseudo-terminal pair, read by mbpoll -m rtu and by pymodbus."""

from __future__ import annotations

import contextlib
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path

from pymodbus.client import ModbusSerialClient
from pymodbus.exceptions import ModbusException

from appliance.estimator import Status
from tests.firmware_bridge.conftest import floats, running, wait_for
from tests.system_tools import need_tool


@contextlib.contextmanager
def pty_pair(tmp_path: Path) -> Iterator[tuple[Path, Path]]:
    """Two linked pseudo-terminals made by socat: (server side, client side)."""
    a, b = tmp_path / "ttyV0", tmp_path / "ttyV1"
    process = subprocess.Popen([need_tool("socat"), "-d", "-d", f"pty,raw,echo=0,link={a}",
                                f"pty,raw,echo=0,link={b}"], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: a.exists() and b.exists(), what="socat's ptys")
        yield a, b
    finally:
        process.terminate()
        process.wait(timeout=10)


def _mbpoll_rtu(device: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([need_tool("mbpoll"), "-q", "-m", "rtu", "-b", "19200", "-P", "none", "-a",
                           "1", "-0", "-1", "-o", "2", *args, str(device)], capture_output=True, text=True,
                          timeout=30)


def test_rtu_with_mbpoll_and_pymodbus(tmp_path):
    need_tool("mbpoll")  # before the daemon starts: skipped (CI: failed) when missing
    with pty_pair(tmp_path) as (server_side, client_side):
        text = f'[outputs.modbus_rtu]\nport = "{server_side}"\nbaud = 19200\nparity = "N"\n'
        with running(text):
            def heartbeat() -> int | None:
                done = _mbpoll_rtu(client_side, "-t", "3", "-r", "1")
                found = re.search(r"\[1\]:\s+(\d+)", done.stdout)
                return int(found.group(1)) if done.returncode == 0 and found else None

            first = wait_for(heartbeat, timeout=20, what="an RTU answer")
            wait_for(lambda: (h := heartbeat()) is not None and h != first, what="heartbeat to move")
            done = _mbpoll_rtu(client_side, "-t", "3", "-r", "116")
            assert done.returncode != 0 and "Illegal data address" in done.stderr

            client = ModbusSerialClient(str(client_side), baudrate=19200, parity="N", timeout=2)
            assert client.connect()
            try:
                block = wait_for(lambda: (r := client.read_input_registers(100, count=16, device_id=1))
                                 and not r.isError() and r.registers[0] == Status.VALID and r.registers,
                                 what="a valid block over RTU")
                assert all(0 < m < 255 for m in floats(block[6:12]))
                held = client.read_holding_registers(0, count=3, device_id=1)
                assert held.registers[0] == 1
                reply = client.write_register(9010, 0, device_id=1)
                assert reply.isError() and reply.exception_code == 2
            finally:
                client.close()
            # another unit on the line: this server keeps quiet
            client = ModbusSerialClient(str(client_side), baudrate=19200, parity="N", timeout=0.5,
                                        retries=0)
            assert client.connect()
            try:
                with contextlib.suppress(ModbusException):
                    reply = client.read_input_registers(0, count=1, device_id=9)
                    assert reply.isError() and not hasattr(reply, "exception_code")
            finally:
                client.close()


def _heartbeat(client_side: Path) -> int | None:
    done = _mbpoll_rtu(client_side, "-t", "3", "-r", "1")
    found = re.search(r"\[1\]:\s+(\d+)", done.stdout)
    return int(found.group(1)) if done.returncode == 0 and found else None


def test_a_port_that_vanishes_and_returns_is_reopened(tmp_path):
    from tests.firmware_bridge.conftest import output

    with contextlib.ExitStack() as adapter:
        server_side, client_side = adapter.enter_context(pty_pair(tmp_path))
        text = f'[outputs.modbus_rtu]\nport = "{server_side}"\nbaud = 19200\nparity = "N"\n'
        with running(text) as appliance:
            rtu = output(appliance, "ModbusRtuOutput")
            wait_for(lambda: _heartbeat(client_side), timeout=20, what="an RTU answer")
            adapter.close()  # the adapter is unplugged
            wait_for(lambda: rtu.thread.reopens >= 1, timeout=20, what="the loss noticed")
            with pty_pair(tmp_path) as (again_server, again_client):  # and plugged in again
                assert again_server == server_side
                wait_for(lambda: _heartbeat(again_client), timeout=30, what="an answer after it returned")
            assert appliance.loop.counters()["modbus_rtu_reopens"] >= 1


def test_a_parity_the_port_refuses_is_one_clear_line_and_the_appliance_runs(tmp_path, caplog):
    with pty_pair(tmp_path) as (server_side, _):
        text = f'[outputs.modbus_rtu]\nport = "{server_side}"\nbaud = 19200\nparity = "E"\n'
        with running(text) as appliance:
            wait_for(lambda: any("cannot open" in r.getMessage() for r in caplog.records), timeout=20,
                     what="the open error logged")
            ticks = appliance.loop.executed
            wait_for(lambda: appliance.loop.executed > ticks + 5, what="the loop ticking on")
    lines = [r.getMessage() for r in caplog.records if "cannot open" in r.getMessage()]
    assert str(server_side) in lines[0] and "parity E" in lines[0] and "\n" not in lines[0]
    assert not any(r.exc_info for r in caplog.records if r.name == "fieldsense.bridge")
