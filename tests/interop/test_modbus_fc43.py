"""Function 43/14 (read device identification) read by modbus-serial's client (npm): the
conformity level matches the objects offered."""

from __future__ import annotations

import pytest

from appliance import __version__
from tests.firmware_bridge.conftest import output, running, wait_for
from tests.interop.node import run

# the first run installs the locked npm packages (npm ci: a minute or more)
pytestmark = pytest.mark.timeout(900)


def test_modbus_serial_reads_device_identification_and_its_conformity_level():
    with running('[outputs.modbus_tcp]\nport = 0\n') as appliance:
        host, port = wait_for(lambda: output(appliance, "ModbusTcpOutput").address,
                              what="the server to listen")
        [basic] = run("modbus_fc43.js", host, str(port), "1", "1", "0")
        [regular] = run("modbus_fc43.js", host, str(port), "1", "2", "0")
        [one] = run("modbus_fc43.js", host, str(port), "1", "4", "6")
    assert basic["data"] == {"0": "fieldsense", "1": "FS", "2": __version__}
    assert regular["data"]["4"] == "fieldsense perception appliance"
    assert one["data"] == {"6": "bridge-test"}  # individual access: the site name
    # regular objects (0x04-0x06) with individual access, no extended ones (0x80-0xFF)
    assert {r["conformityLevel"] for r in (basic, regular, one)} == {0x82}
