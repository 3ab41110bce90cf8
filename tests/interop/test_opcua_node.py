"""[outputs.opcua] browsed and read by node-opcua's client: variable types, the standard
properties by their namespace 0 names, units, and a method call over Basic256Sha256 with a
trusted client certificate as the user identity."""

from __future__ import annotations

import json

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.serialization import Encoding

from tests.appliance.broker import free_port
from tests.appliance.test_opcua import CLIENT_URI, SITE, pki, section  # noqa: F401 (pki: fixture)
from tests.firmware_bridge.conftest import output, running, wait_for
from tests.interop.node import run

# the first run installs the locked npm packages (npm ci: a minute or more)
pytestmark = pytest.mark.timeout(900)

ANALOG, MULTISTATE = "ns=0;i=2368", "ns=0;i=2376"  # AnalogItemType, MultiStateDiscreteType


def test_node_opcua_reads_standard_types_properties_and_calls_a_method(pki, tmp_path):  # noqa: F811
    pem = tmp_path / "client.pem"
    pem.write_bytes(x509.load_der_x509_certificate((pki / "client.der").read_bytes())
                    .public_bytes(Encoding.PEM))
    port = free_port()
    job = {"endpoint": f"opc.tcp://127.0.0.1:{port}", "applicationUri": CLIENT_URI,
           "cert": str(pem), "certDer": str(pki / "client.der"), "key": str(pki / "client-key.pem"),
           "serverCert": str(pki / "server.der"), "pkiFolder": str(tmp_path / "node-pki"),
           "namespace": f"urn:fieldsense:{SITE}",
           "variables": ["scene_stats/mean_r", "system/loop_rate", "scene_stats/status",
                         "system/heartbeat"],
           "method": {"object": "scene_stats", "name": "scene_stats.enable()", "value": 1}}
    with running(section(pki, port, "allow_writes = true\n")) as appliance:
        wait_for(lambda: output(appliance, "OpcuaOutput").updates > 2, what="values shown")
        [got] = run("opcua_read.js", json.dumps(job), timeout=90)
    mean, rate, status, beat = (got["variables"][p] for p in job["variables"])
    assert [v["typeDefinition"] for v in (mean, rate, status, beat)] == [[ANALOG], [ANALOG],
                                                                         [MULTISTATE], [ANALOG]]
    assert mean["dataType"] == "ns=0;i=10" and 0 < mean["value"] < 255  # Float
    assert mean["properties"]["EURange"] == {"low": 0, "high": 255}
    units = rate["properties"]["EngineeringUnits"]
    assert units["unitId"] == 4740186 and units["displayName"]["text"] == "Hz"  # UNECE "HTZ"
    assert [t["text"] for t in status["properties"]["EnumStrings"]][:2] == ["no_data", "valid"]
    assert status["properties"]["browseNames"] == ["EnumStrings"]  # no units on an enumeration
    assert sorted(mean["properties"]["browseNames"]) == ["EURange", "EngineeringUnits"]  # ns 0
    assert beat["properties"]["browseNames"] == ["EURange"]  # a count: no unit
    assert status["dataType"] == "ns=0;i=5" and status["value"] == 1  # UInt16, valid
    assert got["method"] == "Good"
