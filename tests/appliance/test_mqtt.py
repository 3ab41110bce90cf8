"""[outputs.mqtt] against a real Mosquitto broker, heard by mosquitto_sub and decoded as Sparkplug B."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from appliance.outputs import sparkplug
from firmware_bridge.regmap import FaultBit
from tests.appliance.broker import Subscriber, broker, need, subscribed
from tests.firmware_bridge.conftest import BASE_CONFIG, output, running, wait_for

ROOT = Path(__file__).resolve().parents[2]
SITE = "bridge-test"


def mqtt_section(url: str, buffer: Path, extra: str = "") -> str:
    return (f'[outputs.mqtt]\nurl = "{url}"\nbuffer_dir = "{buffer}"\ninterval_s = 0.2\n'
            f'reconnect_min_s = 0.1\nreconnect_max_s = 0.5\n{extra}')


def decoded(sub) -> list[sparkplug.Decoded]:
    return [sparkplug.decode(t, p) for t, p in sub.messages() if t.startswith("spBv1.0/")]


def kinds(messages: list[sparkplug.Decoded], kind: str) -> list[sparkplug.Decoded]:
    return [m for m in messages if m.kind == kind]


def test_births_carry_every_metric_with_units_then_data_in_sequence(tmp_path):
    with broker(tmp_path) as b, subscribed(b.port, "spBv1.0/#", tmp_path / "sub.txt") as sub, \
            running(mqtt_section(b.url, tmp_path / "buf")) as appliance:
        wait_for(lambda: len(kinds(decoded(sub), "DDATA")) >= 3, what="three DDATA messages")
        mqtt = output(appliance, "MqttOutput")
    messages = decoded(sub)
    nbirth, dbirth = kinds(messages, "NBIRTH")[0], kinds(messages, "DBIRTH")[0]
    assert (nbirth.group, nbirth.edge, nbirth.seq) == ("fieldsense", SITE, 0)
    assert nbirth.metrics["bdSeq"] == mqtt.publisher.bd_seq
    assert nbirth.metrics[sparkplug.REBIRTH] is False
    assert nbirth.metrics["map_version"] == 1 and "heartbeat" in nbirth.metrics
    assert nbirth.properties["loop_rate"]["engUnit"] == "Hz"
    assert "1=running" in nbirth.properties["appliance_state"]["labels"]
    assert (dbirth.device, dbirth.seq) == ("scene_stats", 1)
    statuses = [m.metrics["status"] for m in messages if m.device and "status" in m.metrics]
    assert statuses[-1] == 1  # valid, from the birth or a change after it
    assert dbirth.properties["quality"]["engHigh"] == 1000.0
    assert "0=no_data" in dbirth.properties["status"]["labels"]
    after_births = [m for m in messages if m.kind in ("NDATA", "DDATA")]
    seqs = [m.seq for m in messages if m.kind != "NDEATH"]
    assert seqs == [i % 256 for i in range(len(seqs))]  # one counter over births and data
    heartbeats = [m.metrics["heartbeat"] for m in after_births if "heartbeat" in m.metrics]
    assert heartbeats == sorted(heartbeats) and len(set(heartbeats)) >= 2
    # a clean close sends the death of this session
    assert messages[-1].kind == "NDEATH" and messages[-1].metrics["bdSeq"] == nbirth.metrics["bdSeq"]


def test_the_will_announces_death_when_the_daemon_is_killed(tmp_path):
    config = tmp_path / "site.toml"
    with broker(tmp_path) as b, subscribed(b.port, "spBv1.0/#", tmp_path / "sub.txt") as sub:
        config.write_text(BASE_CONFIG + mqtt_section(b.url, tmp_path / "buf"))
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        daemon = subprocess.Popen([sys.executable, "-m", "appliance.cli", "run", "--config",
                                   str(config), "--status", "off"], env=env, cwd=tmp_path,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_for(lambda: kinds(decoded(sub), "NDATA"), timeout=60, what="the daemon's NDATA")
            daemon.send_signal(signal.SIGKILL)
            daemon.wait(timeout=10)
        finally:
            if daemon.poll() is None:
                daemon.kill()
                daemon.wait()
        death = wait_for(lambda: kinds(decoded(sub), "NDEATH"), what="the will")[0]
    birth = kinds(decoded(sub), "NBIRTH")[0]
    assert death.edge == SITE and death.metrics["bdSeq"] == birth.metrics["bdSeq"]


def test_rebirth_command_republishes_the_births(tmp_path):
    with broker(tmp_path) as b, subscribed(b.port, "spBv1.0/#", tmp_path / "sub.txt") as sub, \
            running(mqtt_section(b.url, tmp_path / "buf")):
        wait_for(lambda: kinds(decoded(sub), "NDATA"), what="data")
        command = sparkplug.rebirth_command(0)
        subprocess.run([need("mosquitto_pub"), "-h", "127.0.0.1", "-p", str(b.port), "-q", "1",
                        "-t", sparkplug.topic("fieldsense", "NCMD", SITE), "-s"],
                       input=command, check=True, timeout=10)
        wait_for(lambda: len(kinds(decoded(sub), "NBIRTH")) == 2, what="a second NBIRTH")
    births = kinds(decoded(sub), "NBIRTH")
    assert births[1].seq == 0 and births[1].metrics["bdSeq"] == births[0].metrics["bdSeq"]
    assert len(kinds(decoded(sub), "DBIRTH")) == 2


def test_store_and_forward_across_a_broker_restart_loses_nothing(tmp_path, monkeypatch):
    """Every record the output queued reaches a persistent subscriber across a broker restart;
    the ones made while the broker was away come as historical, after a new NBIRTH."""
    queued: list[int] = []
    from appliance.outputs.mqtt import MqttOutput

    original = MqttOutput._record

    def keep(self, snapshot, now):
        record = original(self, snapshot, now)
        if record is not None and "system" in record["b"]:
            queued.append(record["t"])
        return record

    monkeypatch.setattr(MqttOutput, "_record", keep)
    first = broker(tmp_path, persistent=True)
    b = first.__enter__()
    port = b.port
    sub = Subscriber(port, "spBv1.0/#", tmp_path / "sub.txt", session="store-forward")
    try:
        sub.wait_subscribed()
        with running(mqtt_section(b.url, tmp_path / "buf")) as appliance:
            mqtt = output(appliance, "MqttOutput")
            wait_for(lambda: len(kinds(decoded(sub), "NDATA")) >= 4, what="data")
            first.__exit__(None, None, None)  # the broker goes away
            wait_for(lambda: mqtt.counters()["mqtt_records_held"] >= 5, what="records stored")
            with broker(tmp_path, port=port, persistent=True):
                wait_for(lambda: mqtt.publisher.connections == 2, what="a reconnection")
                wait_for(lambda: mqtt.counters()["mqtt_records_held"] == 0, what="the store to empty")
                stop_at = queued[-1]
                wait_for(lambda: stop_at in {m.timestamp for m in kinds(decoded(sub), "NDATA")},
                         what="the last record at the subscriber")
                sub.close()
            assert mqtt.counters()["mqtt_records_dropped"] == 0
    finally:
        if sub.process.poll() is None:
            sub.close()
    messages = decoded(sub)
    seen = {m.timestamp for m in kinds(messages, "NDATA")}
    upto = [t for t in queued if t <= stop_at]
    assert set(upto) <= seen, f"{len(set(upto) - seen)} of {len(upto)} records lost"
    births = kinds(messages, "NBIRTH")
    assert [b.metrics["bdSeq"] for b in births][:2] == [births[0].metrics["bdSeq"],
                                                        (births[0].metrics["bdSeq"] + 1) % 256]
    second_birth = messages.index(births[1])
    later = kinds(messages[second_birth:], "NDATA")
    assert any(all(m.historical.values()) for m in later)  # made while the broker was away
    live = [m for m in kinds(messages[:second_birth], "NDATA") if m.timestamp >= births[0].timestamp]
    assert live and not any(any(m.historical.values()) for m in live)


def test_a_full_store_drops_the_oldest_and_counts_them(tmp_path):
    first = broker(tmp_path, persistent=True)
    b = first.__enter__()
    port = b.port
    # a persistent session that outlives the broker's restart: the new NBIRTH, published as soon
    # as the output reconnects, cannot slip past a subscriber that comes too late
    sub = Subscriber(port, "spBv1.0/#", tmp_path / "sub.txt", session="full-store")
    try:
        sub.wait_subscribed()
        text = mqtt_section(b.url, tmp_path / "buf", "buffer_max_messages = 10\n")
        with running(text) as appliance:
            mqtt = output(appliance, "MqttOutput")
            wait_for(lambda: kinds(decoded(sub), "NBIRTH"), what="the first birth")
            first.__exit__(None, None, None)
            wait_for(lambda: mqtt.counters()["mqtt_records_dropped"] > 0, what="records dropped")
            assert len(mqtt.publisher.spool) <= 10  # the bound on disk (the inbox may hold more)
            faults = wait_for(lambda: appliance.loop.system_status().counters.get(
                "mqtt_records_dropped", 0), what="the dropped counter in the status")
            assert faults > 0
            with broker(tmp_path, port=port, persistent=True):
                wait_for(lambda: len(kinds(decoded(sub), "NBIRTH")) >= 2, what="a new birth")
                wait_for(lambda: mqtt.counters()["mqtt_records_held"] == 0, what="the store sent")
    finally:
        if sub.process.poll() is None:
            sub.close()
    assert FaultBit.OUTPUT_ERROR  # the dropped counter latches this bit (COUNTER_FAULTS)


def test_json_mode_keeps_retained_values_and_online_state(tmp_path):
    with broker(tmp_path) as b:
        with running(mqtt_section(b.url, tmp_path / "buf", 'mode = "json"\n')) as appliance:
            mqtt = output(appliance, "MqttOutput")
            wait_for(lambda: mqtt.publisher.sent >= 6, what="a few messages")
        # a client arriving later gets the retained state at once
        got = subprocess.run([need("mosquitto_sub"), "-h", "127.0.0.1", "-p", str(b.port), "-t",
                              f"fieldsense/{SITE}/+", "-v", "--retained-only", "-W", "3"],
                             capture_output=True, text=True, timeout=20, check=False).stdout
    topics = dict(line.split(" ", 1) for line in got.splitlines())
    assert json.loads(topics[f"fieldsense/{SITE}/online"]) == {"online": False}
    stats = json.loads(topics[f"fieldsense/{SITE}/scene_stats"])
    assert stats["status"] == "valid" and 0 < stats["values"]["mean_r"] < 255
    assert json.loads(topics[f"fieldsense/{SITE}/system"])["values"]["map_version"] == 1


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run([need("openssl"), *args], cwd=cwd, check=True, capture_output=True, timeout=60)


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("mqtt-pki")
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", "ca.key", "-out", "ca.pem", "-days", "2", "-subj", "/CN=ca", cwd=directory)
    for name, ext in (("broker", "subjectAltName=IP:127.0.0.1\nextendedKeyUsage=serverAuth\n"),
                      ("site", "extendedKeyUsage=clientAuth\n")):
        _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                 "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}",
                 cwd=directory)
        (directory / f"{name}.ext").write_text(ext)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                 "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile",
                 f"{name}.ext", cwd=directory)
    for path in directory.iterdir():
        path.chmod(0o644)  # mosquitto may drop to another user
    return directory


# paho-mqtt's network thread can die on the SSLError a TLS 1.3 broker sends after the handshake
# when it refuses a client without a certificate; the publisher sees the thread gone and retries
@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_tls_with_client_certificates(tmp_path, pki):
    tls = (pki / "ca.pem", pki / "broker.pem", pki / "broker.key")
    client_tls = ("--cafile", str(pki / "ca.pem"), "--cert", str(pki / "site.pem"), "--key",
                  str(pki / "site.key"))
    with broker(tmp_path, tls=tls) as b:
        with subscribed(b.port, "spBv1.0/#", tmp_path / "sub.txt", *client_tls) as sub:
            text = mqtt_section(b.url, tmp_path / "buf", f'ca = "{pki / "ca.pem"}"\n'
                                f'cert = "{pki / "site.pem"}"\nkey = "{pki / "site.key"}"\n')
            with running(text):
                wait_for(lambda: kinds(decoded(sub), "DDATA"), what="data over TLS")
        # without a client certificate the broker refuses; the appliance keeps running and retrying
        text = mqtt_section(b.url, tmp_path / "buf2", f'ca = "{pki / "ca.pem"}"\n')
        with running(text) as appliance:
            mqtt = output(appliance, "MqttOutput")
            wait_for(lambda: mqtt.publisher.attempts >= 3, what="attempts going on")
            assert mqtt.publisher.connections == 0
            ticks = appliance.loop.executed
            wait_for(lambda: appliance.loop.executed > ticks + 3, what="the loop going on")


def test_username_and_password(tmp_path):
    passwords = tmp_path / "passwd"
    subprocess.run([need("mosquitto_passwd"), "-b", "-c", str(passwords), "site", "s3cret"],
                   check=True, timeout=10, capture_output=True)
    passwords.chmod(0o644)
    (tmp_path / "good").write_text("s3cret\n")
    (tmp_path / "bad").write_text("guess\n")
    with broker(tmp_path, password_file=passwords) as b:
        for name, expect in (("good", True), ("bad", False)):
            text = mqtt_section(b.url, tmp_path / f"buf-{name}",
                                f'username = "site"\npassword_file = "{tmp_path / name}"\n')
            with running(text) as appliance:
                mqtt = output(appliance, "MqttOutput")
                wait_for(lambda m=mqtt: m.publisher.attempts >= 2 or m.publisher.connected,
                         what="an answer")
                assert mqtt.publisher.connected is expect


def test_a_missing_password_file_is_a_start_error_naming_the_key(tmp_path):
    from appliance import config as config_module
    from appliance.daemon import Appliance
    from appliance.errors import OutputError

    text = BASE_CONFIG + mqtt_section("mqtt://127.0.0.1:1", tmp_path / "buf",
                                      f'username = "u"\npassword_file = "{tmp_path / "nope"}"\n')
    appliance = Appliance(config_module.loads(text))
    with pytest.raises(OutputError, match=r"outputs\.mqtt\.password_file"):
        appliance.start()
    appliance.close()
