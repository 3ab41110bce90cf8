"""Helpers for the bridge tests: an appliance on a simulated camera run in a thread, free ports."""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from appliance import config as config_module
from appliance.daemon import Appliance

BASE_CONFIG = """
[site]
name = "bridge-test"
[loop]
rate_hz = 30.0
[devices.cam]
url = "sim://testcard?seed=1&fps=30"
[estimators.scene_stats]
camera = "cam"
rate_hz = 30.0
"""


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def floats(registers: list[int]) -> list[float]:
    """ABCD float32 pairs -> floats."""
    return [struct.unpack(">f", struct.pack(">HH", registers[i], registers[i + 1]))[0]
            for i in range(0, len(registers), 2)]


def wait_for(predicate: Callable[[], Any], timeout: float = 10.0, what: str = "condition") -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


@contextlib.contextmanager
def running(text: str, estimators: str = BASE_CONFIG) -> Iterator[Appliance]:
    """Start an appliance from config ``estimators + text`` and run its loop in a thread."""
    config = config_module.loads(estimators + text, source="test")
    appliance = Appliance(config)
    thread = threading.Thread(target=appliance.run, name="test-loop", daemon=True)
    try:
        appliance.start()
        thread.start()
        wait_for(lambda: appliance.loop.executed > 2, what="the loop to tick")
        yield appliance
    finally:
        appliance.stop()
        if thread.is_alive():
            thread.join(timeout=10.0)
        appliance.close()


def output(appliance: Appliance, cls_name: str) -> Any:
    return next(o for o in appliance.outputs if type(o).__name__ == cls_name)


@pytest.fixture
def tcp_appliance() -> Iterator[tuple[Appliance, int]]:
    """Appliance with a Modbus TCP server on a free port, writes off."""
    with running('[outputs.modbus_tcp]\nport = 0\n') as appliance:
        server = output(appliance, "ModbusTcpOutput")
        address = wait_for(lambda: server.address, what="the server to listen")
        yield appliance, address[1]
