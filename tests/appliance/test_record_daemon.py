"""Recording from the running daemon: the record command over Modbus (pymodbus client) and OPC UA
(asyncua client), files in the state directory under [record] max_bytes (oldest deleted first),
results with the inputs their steps used and image annotations, read back with mcap and the
Foxglove schemas, a step-by-step replay giving the live results, face cameras left out."""

from __future__ import annotations

import asyncio
import json
import os
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from pymodbus.client import ModbusTcpClient

from appliance import config as config_module
from appliance.cli import main as cli_main
from appliance.commands.status import query, summary
from appliance.errors import ConfigError
from appliance.recording.live import recorded_devices, wait_idle
from appliance.recording.mcap_file import JsonDecoderFactory
from appliance.recording.steps import replay_steps
from firmware_bridge.regmap import RECORD_ADDRESS, map_for_config
from tests.appliance.broker import free_port
from tests.firmware_bridge.conftest import output, running, wait_for

SITE = """
[site]
name = "rec-test"
[loop]
rate_hz = 30.0
[devices.cam]
url = "sim://testcard?seed=1&fps=30&width=160&height=120"
[devices.eyecam]
url = "sim://eye?seed=1&fps=30"
[devices.arm]
url = "sim://tracker"
[estimators.scene_stats]
camera = "cam"
rate_hz = 30.0
[estimators.eye]
camera = "eyecam"
worker = "inline"
method = "dt"
[estimators.gesture]
tracker = "arm"
"""
KIOSK = Path(__file__).parents[2] / "deploy" / "kiosk.toml"


@pytest.fixture(autouse=True)
def state_dir(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("STATE_DIRECTORY", str(tmp_path / "state"))
    return tmp_path / "state" / "recordings"


def recordings(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.mcap"))


def decoded(path: Path) -> dict[str, list]:
    """Topic -> decoded messages (every message must decode)."""
    topics: dict[str, list] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        for _, channel, _, message in reader.iter_decoded_messages():
            topics.setdefault(channel.topic, []).append(message)
    return topics


def modbus(text: str = "") -> str:
    return f"[outputs.modbus]\nallow_writes = true\n[outputs.modbus_tcp]\nport = 0\n{text}"


def test_modbus_command_records_into_the_state_directory(state_dir):
    with running(modbus(), SITE) as appliance:
        server = output(appliance, "ModbusTcpOutput")
        host, port = wait_for(lambda: server.address, what="the server to listen")
        wait_for(lambda: all(d.status().samples for d in appliance.devices.values()),
                 what="every device's first sample")
        client = ModbusTcpClient(host, port=port)
        assert client.connect()
        try:
            assert not client.write_register(RECORD_ADDRESS, 5).isError()
            left = wait_for(lambda: client.read_holding_registers(RECORD_ADDRESS, count=3)
                            .registers[0], what="seconds left to read")
            assert 1 <= left <= 5
            report = query(host, port, 1, map_for_config(config_module.loads(SITE + modbus())))
            assert report["map_matches"] and report["recording"]["seconds_left"] <= 5
            assert "recording: " in summary(report)
            assert wait_idle(appliance.recorder)
            # N above [record] max_seconds: accepted by the register, refused by the appliance
            assert not client.write_register(RECORD_ADDRESS, 700).isError()
            wait_for(lambda: client.read_holding_registers(9000, count=1).registers[0] == 2,
                     what="command.result failed")
        finally:
            client.close()
    files = recordings(state_dir)
    assert len(files) == 1 and not list(Path.cwd().glob("*.mcap"))
    topics = decoded(files[0])
    for topic in ("/cam/image", "/cam/calibration", "/eyecam/image", "/arm/raw", "/arm/records",
                  "/results/scene_stats", "/results/eye", "/results/gesture"):
        assert topics.get(topic), topic
    assert topics["/cam/image"][0].width == 160
    step = topics["/results/gesture"][-1]
    assert step["inputs"]["tracker"]["device"] == "arm" and step["inputs"]["tracker"]["records"]
    frame = topics["/results/scene_stats"][-1]["inputs"]["camera"]
    stamps = {m.timestamp.ToNanoseconds() for m in topics["/cam/image"]}
    assert round(frame["time"] * 1e9) in stamps  # the frame the step used is in the file
    found = [s for s in topics["/results/eye"] if s["values"].get("found")]
    assert found and topics.get("/results/eye/annotations")
    ellipse = topics["/results/eye/annotations"][-1].points[0]
    assert len(ellipse.points) >= 16


def test_stop_command_ends_a_recording_early(state_dir):
    with running("", SITE) as appliance:
        appliance.published.submit([("command.record", 600)])
        wait_for(lambda: appliance.recorder.counters()["record_active"], what="recording")
        cam = appliance.devices["cam"]
        first = cam.status().samples
        wait_for(lambda: cam.status().samples > first + 5, what="frames while recording")
        assert appliance.recorder.counters()["record_seconds_left"] > 500
        appliance.published.submit([("command.record", 0)])
        assert wait_idle(appliance.recorder)
        assert appliance.recorder.counters()["record_active"] == 0
        assert appliance.recorder.counters()["record_files"] == 1
    assert decoded(recordings(state_dir)[0])["/cam/image"]


def test_start_up_recording_replays_step_by_step_to_the_live_results(state_dir, capsys):
    with running("[record]\nstart_s = 2\n", SITE) as appliance:
        assert wait_idle(appliance.recorder, 60)
        assert appliance.recorder.counters()["record_dropped"] == 0
    (path,) = recordings(state_dir)
    figures = replay_steps(path)
    assert set(figures) == {"scene_stats", "eye", "gesture"}
    for name, got in figures.items():
        assert got.steps > 0, name
        assert got.differ == 0 and got.missing == 0, (name, got)
        assert got.first_step == 1 and got.gaps == 0
        assert got.equal + got.within == got.steps
    assert cli_main(["replay", str(path), "--steps"]) == 0
    assert "eye: " in capsys.readouterr().out
    lines = path.with_suffix(".jsonl")  # the same file plays through the loop as well
    assert cli_main(["replay", str(path), "--speed", "0", "--jsonl", str(lines)]) == 0
    assert {json.loads(line)["estimator"] for line in lines.read_text().splitlines()
            if "estimator" in line} >= {"scene_stats", "gesture"}
    assert recordings(state_dir) == [path]  # a replay records nothing (its config asks start_s)


def test_shadow_regions_become_outlines_and_boxes():
    import numpy as np
    from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation

    from appliance.estimator import Result
    from appliance.recording.annotations import annotations_for

    labels = np.zeros((120, 160), np.uint8)
    labels[20:60, 30:70] = 255  # an object
    labels[60:80, 30:90] = 50  # its shadow
    values = {f"obj1_{k}": v for k, v in zip("xywh", (30, 20, 40, 40), strict=True)}
    result = Result(values, extra={"labels": labels})
    message = annotations_for("shadow", result, 1.5)
    loops = [p for p in message.points if p.type == PointsAnnotation.LINE_LOOP]
    assert len(loops) == 3  # the object's outline, the shadow's, the object's box
    xs = sorted({round(q.x) for q in loops[0].points})
    assert xs[0] == 30 and xs[-1] == 69
    assert loops[0].timestamp.ToNanoseconds() == 1_500_000_000
    assert annotations_for("scene_stats", result, 1.5) is None


def test_opcua_method_starts_a_recording(state_dir):
    from asyncua import Client, ua

    port = free_port()
    text = (f'[outputs.opcua]\nendpoint = "opc.tcp://127.0.0.1:{port}"\n'
            'security_policies = ["None"]\nallow_anonymous = true\nallow_writes = true\n')
    with running(text, SITE) as appliance:
        opcua = output(appliance, "OpcuaOutput")
        wait_for(lambda: opcua.listening.is_set(), what="the OPC UA server", timeout=60)

        async def call() -> None:
            async with Client(f"opc.tcp://127.0.0.1:{port}", timeout=20) as client:
                ns = await client.get_namespace_index("urn:fieldsense:rec-test")
                site = await client.nodes.objects.get_child([f"{ns}:rec-test"])
                method = await site.get_child([f"{ns}:record"])
                await site.call_method(method, ua.Variant(1, ua.VariantType.Int32))
                with pytest.raises(ua.UaStatusCodeError):  # above max_seconds: refused
                    await site.call_method(method, ua.Variant(9999, ua.VariantType.Int32))

        asyncio.run(call())
        assert wait_idle(appliance.recorder)
        assert appliance.recorder.counters()["record_files"] == 1
    assert set(json.loads(decoded_metadata(recordings(state_dir)[0])["devices"])) == {
        "cam", "eyecam", "arm"}


def test_max_bytes_deletes_the_oldest_recordings_first(state_dir):
    state_dir.mkdir(parents=True)
    old = []
    for index in range(3):
        path = state_dir / f"old-{index}.mcap"
        path.write_bytes(b"\0" * 7_000_000)
        os.utime(path, (time.time() - 1000 + index, time.time() - 1000 + index))
        old.append(path)
    with running("[record]\nmax_bytes = 20000000\n", SITE) as appliance:
        appliance.published.submit([("command.record", 3)])
        wait_for(lambda: appliance.recorder.counters()["record_active"], what="recording")
        assert wait_idle(appliance.recorder, 60)
    survivors = [p for p in old if p.exists()]
    assert survivors == old[len(old) - len(survivors):]  # the oldest went first
    assert len(survivors) < 3
    assert sum(p.stat().st_size for p in recordings(state_dir)) <= 20_000_000


def test_face_camera_is_recorded_only_when_named():
    kiosk = config_module.load(KIOSK)
    assert "kiosk_camera" not in recorded_devices(kiosk)
    text = KIOSK.read_text()
    named = config_module.loads(text + '\n[record]\ndevices = ["kiosk_camera"]\n')
    assert recorded_devices(named) == ("kiosk_camera",)
    with pytest.raises(ConfigError, match=r"record\.devices"):
        config_module.loads(text + '\n[record]\ndevices = ["nope"]\n')


def test_kiosk_daemon_recording_leaves_out_the_face_camera(state_dir, tmp_path):
    text = KIOSK.read_text().replace('worker = "process"', 'worker = "inline"')
    text = text.replace("/var/lib/fieldsense/visitors.npz", str(tmp_path / "visitors.npz"))
    text = text.split("[outputs.jsonl]")[0]
    config = config_module.loads(text + "\n[devices.cam]\nurl = \"sim://testcard?fps=30&width=160"
                                 "&height=120\"\n[estimators.cam_stats]\ntype = \"scene_stats\"\n"
                                 "camera = \"cam\"\n", source="kiosk test")
    from appliance.daemon import Appliance

    appliance = Appliance(config)
    import threading

    thread = threading.Thread(target=appliance.run, daemon=True)
    with appliance:
        thread.start()
        wait_for(lambda: appliance.devices["cam"].status().samples, what="a frame")
        appliance.published.submit([("command.record", 600)])
        wait_for(lambda: appliance.recorder.counters()["record_active"], what="recording")
        first = appliance.devices["cam"].status().samples
        wait_for(lambda: appliance.devices["cam"].status().samples > first + 5, what="frames")
        appliance.published.submit([("command.record", 0)])
        assert wait_idle(appliance.recorder, 60)
        appliance.stop()
        thread.join(timeout=10)
    topics = decoded(recordings(state_dir)[0])
    assert topics["/cam/image"]
    assert not [t for t in topics if t.startswith("/kiosk_camera")]
    meta = json.loads(decoded_metadata(recordings(state_dir)[0])["devices"])
    assert set(meta) == {"cam"}


def decoded_metadata(path: Path) -> dict[str, str]:
    with open(path, "rb") as stream:
        for record in make_reader(stream).iter_metadata():
            if record.name == "fieldsense":
                return dict(record.metadata)
    return {}


def test_map_id_counts_the_record_register():
    register_map = map_for_config(config_module.loads(SITE))
    command = register_map.by_address[RECORD_ADDRESS]
    assert command.name == "command.record" and command.action == "record"
    assert {f.address for f in register_map.status_fields} >= {RECORD_ADDRESS + 1, RECORD_ADDRESS + 2}


def test_fault_ring_saves_the_last_seconds_when_a_fault_latches(state_dir):
    with running("[record]\nfault_ring_s = 1.0\n", SITE) as appliance:
        recorder = appliance.recorder
        wait_for(lambda: recorder._armed, what="the ring armed after start-up")
        first = appliance.devices["cam"].status().samples
        wait_for(lambda: appliance.devices["cam"].status().samples > first + 90,
                 what="three seconds more of frames", timeout=60)
        assert not recordings(state_dir)
        appliance.devices["cam"].close()  # the camera goes away: device not OK latches
        wait_for(lambda: recordings(state_dir), what="the ring saved")
        assert wait_idle(recorder)
    (path,) = recordings(state_dir)
    assert path.name.endswith("-fault.mcap")
    topics = decoded(path)
    stamps = [m.timestamp.ToNanoseconds() for m in topics["/cam/image"]]
    assert 0 < (stamps[-1] - stamps[0]) / 1e9 < 2.5  # the last second, not the three before
    assert topics["/results/scene_stats"]
