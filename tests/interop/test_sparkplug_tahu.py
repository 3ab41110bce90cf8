"""[outputs.mqtt]'s Sparkplug B messages from a real Mosquitto, decoded by Eclipse Tahu's
JavaScript codec (npm sparkplug-payload): every message type the node sends, every metric."""

from __future__ import annotations

import math

import pytest

from appliance.outputs import sparkplug
from tests.appliance.broker import broker, subscribed
from tests.appliance.test_mqtt import decoded, kinds, mqtt_section
from tests.firmware_bridge.conftest import output, running, wait_for
from tests.interop.node import run

# the first run installs the locked npm packages (npm ci: a minute or more)
pytestmark = pytest.mark.timeout(900)

UINT32 = ("uptime", "wall_time", "overruns", "skipped_ticks")  # system metrics of type UInt32


def same(ours, theirs) -> bool:
    if isinstance(ours, float) and isinstance(theirs, float):
        return math.isclose(ours, theirs, rel_tol=1e-6) or (math.isnan(ours) and math.isnan(theirs))
    return ours == theirs


def test_tahu_decodes_every_message_and_metric_as_sent(tmp_path):
    capture = tmp_path / "sub.txt"
    with broker(tmp_path) as b, subscribed(b.port, "spBv1.0/#", capture) as sub:
        with running(mqtt_section(b.url, tmp_path / "buf")) as appliance:
            wait_for(lambda: len(kinds(decoded(sub), "DDATA")) >= 2
                     and kinds(decoded(sub), "NDATA"), what="data")
            bd_seq = output(appliance, "MqttOutput").publisher.bd_seq
        wait_for(lambda: kinds(decoded(sub), "NDEATH"), what="the death of a clean close")
    ours = decoded(sub)
    theirs = run("sparkplug_decode.js", str(capture))
    assert [m["topic"].split("/")[2] for m in theirs] == [m.kind for m in ours]
    assert {"NBIRTH", "DBIRTH", "NDATA", "DDATA", "NDEATH"} <= {m.kind for m in ours}
    for mine, tahu in zip(ours, theirs, strict=True):
        metrics = {m["name"]: m for m in tahu["payload"].get("metrics", [])}
        assert metrics.keys() == mine.metrics.keys(), mine.kind
        for name, value in mine.metrics.items():
            assert same(value, metrics[name]["value"]), (mine.kind, name, value, metrics[name])
            assert not metrics[name].get("isHistorical"), (mine.kind, name)  # broker never away
        assert tahu["payload"].get("seq") == mine.seq
    nbirth = next(t["payload"] for t in theirs if "/NBIRTH/" in t["topic"])
    ndeath = next(t["payload"] for t in theirs if "/NDEATH/" in t["topic"])
    birth = {m["name"]: m for m in nbirth["metrics"]}
    assert (birth["bdSeq"]["type"], birth["bdSeq"]["value"]) == ("Int64", bd_seq)
    assert ndeath["metrics"] == [{"name": "bdSeq", "type": "Int64", "value": bd_seq}]
    assert "seq" not in ndeath
    for name in UINT32:
        assert birth[name]["type"] == "UInt32" and isinstance(birth[name]["value"], int), name
    assert birth["wall_time"]["value"] > 1_600_000_000  # seconds since 1970, not null
    assert birth["loop_rate"]["properties"]["engUnit"] == {"type": "String", "value": "Hz"}
    assert birth["loop_rate"]["properties"]["engHigh"] == {"type": "Double", "value": 1000.0}
    assert birth[sparkplug.REBIRTH] == {"name": sparkplug.REBIRTH, "type": "Boolean", "value": False,
                                        "timestamp": birth[sparkplug.REBIRTH]["timestamp"]}
    dbirth = next(t["payload"] for t in theirs if "/DBIRTH/" in t["topic"])
    status = next(m for m in dbirth["metrics"] if m["name"] == "status")
    assert status["type"] == "UInt16" and "0=no_data" in status["properties"]["labels"]["value"]
