"""Sparkplug B conformance of [outputs.mqtt]: the compiled Tahu schema, the value fields, bdSeq, the
QoS of each message type and the historical flag, against a real Mosquitto."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from appliance.outputs import sparkplug
from appliance.outputs.tahu import sparkplug_b_pb2 as pb
from tests.appliance.broker import PROBE, broker, need, subscribed
from tests.appliance.test_mqtt import decoded, kinds, mqtt_section
from tests.firmware_bridge.conftest import running, wait_for

TAHU = Path(sparkplug.__file__).parent / "tahu"


def probe(port: int) -> bool:
    subprocess.run([need("mosquitto_pub"), "-h", "127.0.0.1", "-p", str(port), "-t", PROBE, "-m",
                    "probe"], check=False, timeout=10, capture_output=True)
    return True


def test_the_committed_module_is_what_protoc_makes_of_the_schema(tmp_path):
    protoc = shutil.which("protoc")
    if protoc is None:
        pytest.fail("protoc is not installed (apt-get install protobuf-compiler; .ci/run does it)")
    subprocess.run([protoc, f"--proto_path={TAHU}", f"--python_out={tmp_path}",
                    f"--pyi_out={tmp_path}", "sparkplug_b.proto"], check=True, timeout=60)
    for made in ("sparkplug_b_pb2.py", "sparkplug_b_pb2.pyi"):
        assert (tmp_path / made).read_text() == (TAHU / made).read_text(), made
    assert "SPDX-License-Identifier: EPL-2.0" in (TAHU / "sparkplug_b.proto").read_text()


@pytest.mark.parametrize(("dtype", "value", "field"), [
    (pb.Int16, -2, "int_value"), (pb.UInt16, 65535, "int_value"), (pb.Int32, -70000, "int_value"),
    (pb.UInt32, 4_000_000_000, "long_value"), (pb.Int64, -3, "long_value"),
    (pb.Float, 1.5, "float_value"), (pb.Boolean, True, "boolean_value")])
def test_values_go_in_the_field_tahu_reads_and_decode_back(dtype, value, field):
    raw = sparkplug.data("DDATA", 1, 0, [sparkplug.new_metric("m", dtype, value, 1)])
    metric = pb.Payload.FromString(raw).metrics[0]
    assert metric.WhichOneof("value") == field and metric.datatype == dtype
    assert sparkplug.decode("spBv1.0/g/DDATA/e/d", raw).metrics["m"] == value


def test_bd_seq_is_an_int64_in_the_birth_and_the_death():
    death = pb.Payload.FromString(sparkplug.node_death(7))
    assert not death.HasField("seq")
    assert (death.metrics[0].name, death.metrics[0].datatype, death.metrics[0].long_value) == (
        "bdSeq", pb.Int64, 7)
    birth = pb.Payload.FromString(sparkplug.node_birth(1, 7, [], {}))
    assert (birth.metrics[0].datatype, birth.metrics[0].long_value, birth.seq) == (pb.Int64, 7, 0)


def test_bd_seq_advances_with_every_connect_across_restarts(tmp_path):
    births = []
    with broker(tmp_path) as b:
        for run in range(2):
            with subscribed(b.port, "spBv1.0/#", tmp_path / f"sub{run}.txt") as sub, \
                    running(mqtt_section(b.url, tmp_path / "buf")):
                births.append(wait_for(lambda s=sub: kinds(decoded(s), "NBIRTH"), what="a birth")[0])
    assert births[1].metrics["bdSeq"] == (births[0].metrics["bdSeq"] + 1) % 256
    assert births[0].datatypes["bdSeq"] == pb.Int64


def test_each_message_type_goes_at_its_qos_and_live_data_is_not_historical(tmp_path):
    """Heard at QoS 1, a message arrives at the QoS it was published with (the lower one)."""
    levels = tmp_path / "q.txt"
    with broker(tmp_path) as b, subscribed(b.port, "spBv1.0/#", tmp_path / "sub.txt") as payloads, \
            levels.open("wb") as out:
        listener = subprocess.Popen([need("mosquitto_sub"), "-h", "127.0.0.1", "-p", str(b.port),
                                     "-t", "spBv1.0/#", "-t", PROBE, "-q", "1", "-F", "%t %q"],
                                    stdout=out, stderr=subprocess.DEVNULL)
        try:
            wait_for(lambda: probe(b.port) and PROBE in levels.read_text(), what="the listener")
            with running(mqtt_section(b.url, tmp_path / "buf")):
                wait_for(lambda: len(kinds(decoded(payloads), "NDATA")) >= 2, what="data")
            wait_for(lambda: "NDEATH" in levels.read_text(), what="the death")
        finally:
            listener.terminate()
            listener.wait(timeout=10)
    qos = {}
    for line in levels.read_text().splitlines():
        topic, _, level = line.partition(" ")
        qos.setdefault(topic.split("/")[2] if topic.startswith("spBv1.0/") else "", set()).add(level)
    assert qos["NBIRTH"] == {"0"} and qos["DBIRTH"] == {"0"}
    assert qos["NDATA"] == {"1"} and qos["DDATA"] == {"1"}  # the configured qos (default 1)
    assert qos["NDEATH"] == {"1"}
    data = [m for m in decoded(payloads) if m.kind in ("NDATA", "DDATA")]
    assert data and not any(any(m.historical.values()) for m in data)  # the broker never went away
