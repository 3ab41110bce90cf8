"""``fieldsense record``: one MCAP file whose every message decodes with ``mcap`` and the Foxglove
schemas, that a killed recorder or a full disk leaves readable."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections import Counter
from pathlib import Path

import pytest

from appliance import config as config_module
from appliance.recording.mcap_file import (
    JsonDecoderFactory,
    Recording,
    decode_image,
    decode_intrinsics,
    decode_record,
)
from appliance.recording.recorder import Recorder
from drivers.fastrak_protocol import OutputList, RecordFramer
from tests.appliance.recording_site import DEVICES, record, record_process
from tests.appliance.test_spool import small_disk


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    out, ended = record(tmp_path_factory.mktemp("record"), DEVICES)
    assert ended == "duration"
    return out


def test_every_message_decodes_with_mcap_and_the_foxglove_schemas(recorded):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    topics: Counter[str] = Counter()
    schemas = {}
    with open(recorded, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        for schema, channel, _, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            topics[channel.topic] += 1
            schemas[channel.topic] = schema.name
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert schemas == {
        "/cam/image": "foxglove.RawImage", "/cam/calibration": "foxglove.CameraCalibration",
        "/rig/left/image": "foxglove.RawImage", "/rig/right/image": "foxglove.RawImage",
        "/rig/left/calibration": "foxglove.CameraCalibration",
        "/rig/right/calibration": "foxglove.CameraCalibration",
        "/arm/raw": "google.protobuf.BytesValue", "/arm/records": "fieldsense.TrackerRecord"}
    assert topics["/rig/left/image"] == topics["/rig/right/image"] > 0
    assert topics["/cam/calibration"] == 1 and topics["/arm/records"] > 0
    resolved = config_module.loads(metadata["fieldsense"]["config"])  # valid TOML, our config
    assert set(resolved.devices) == {"cam", "rig", "arm"}


def test_images_calibrations_and_the_baseline_in_the_right_projection(recorded):
    recording = Recording(recorded)
    assert not recording.truncated
    by_topic: dict[str, list] = {}
    for message in recording.messages():
        by_topic.setdefault(message.topic, []).append(message)
    left, base_left = decode_intrinsics(by_topic["/rig/left/calibration"][0])
    _, base_right = decode_intrinsics(by_topic["/rig/right/calibration"][0])
    assert (left.fx, left.width, left.height) == (450.0, 320, 200)  # testcard-stereo's fx
    assert base_left == 0.0 and base_right == pytest.approx(0.075)  # P[3] = -fx * B
    assert decode_image(by_topic["/rig/left/image"][0]).shape == (200, 320)
    assert decode_image(by_topic["/cam/image"][0]).shape == (480, 640, 3)
    times = [m.log_time_ns for m in by_topic["/cam/image"]]
    assert times == sorted(times) and len(set(times)) == len(times)  # capture times


def test_the_raw_bytes_frame_to_the_records_the_driver_decoded(recorded):
    from google.protobuf.wrappers_pb2 import BytesValue

    recording = Recording(recorded)
    framing = recording.devices["arm"]
    framer = RecordFramer({int(s): OutputList.parse(framing["items"])
                           for s in framing["stations"].split(",")}, framing["format"],
                          framing["units"])
    reframed = []
    for message in recording.messages({"/arm/raw"}):
        reframed += framer.feed(BytesValue.FromString(message.data).value, message.log_time_ns / 1e9)
    decoded = [decode_record(m) for m in recording.messages({"/arm/records"})]
    assert len(decoded) > 100
    assert [(r.station, r.position) for r in reframed[:len(decoded)]] == \
        [(r.station, r.position) for r in decoded]


def _record_process(tmp_path: Path, out: Path, *extra: str) -> subprocess.Popen:
    return record_process(tmp_path, DEVICES, out, *extra, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)


def test_a_recorder_killed_with_sigkill_leaves_a_file_that_reads(tmp_path):
    out = tmp_path / "killed.mcap"
    process = _record_process(tmp_path, out, "--duration", "60")
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not out.exists() or out.stat().st_size < 6_000_000):
            time.sleep(0.1)
    finally:
        process.send_signal(signal.SIGKILL)
        process.communicate()
    recording = Recording(out)
    counts = Counter(m.topic for m in recording.messages())
    assert counts["/cam/image"] > 0 and counts["/arm/records"] > 0
    last = [m for m in recording.messages({"/cam/image"})][-1]
    assert decode_image(last).shape == (480, 640, 3)


def test_max_bytes_stops_with_a_complete_file_under_the_bound(tmp_path):
    out = tmp_path / "bounded.mcap"
    process = _record_process(tmp_path, out, "--duration", "60", "--max-bytes", "12000000")
    _, err = process.communicate(timeout=90)
    assert process.returncode == 0, err
    assert "--max-bytes" in err and out.stat().st_size <= 12_000_000
    recording = Recording(out)
    assert not recording.truncated and sum(1 for _ in recording.messages()) > 0


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a small tmpfs needs root")
def test_a_full_disk_stops_with_exit_1_and_what_was_written_reads(tmp_path):
    with small_disk(tmp_path / "disk", "20m") as disk:
        out = disk / "full.mcap"
        process = _record_process(tmp_path, out, "--duration", "60")
        _, err = process.communicate(timeout=90)
        assert process.returncode == 1, err
        assert "file system is full" in err
        recording = Recording(out)
        counts = Counter(m.topic for m in recording.messages())
        assert counts["/cam/image"] > 0 and counts["/rig/left/image"] > 0
        from appliance.recording.replay import replay

        figures = replay(out, speed=0)  # what it wrote replays
        assert figures["truncated"] and figures["ticks"] > 0


def test_a_recording_recorded_again_ends_with_it_and_keeps_the_line_bytes(recorded, tmp_path):
    site = tmp_path / "again.toml"
    site.write_text("".join(f'[devices.{name}]\nurl = "mcap://{recorded}?device={name}"\n'
                            for name in ("cam", "arm")))
    out = tmp_path / "again.mcap"
    assert Recorder(config_module.load(site), out, duration_s=1000.0).run() == "duration"
    again = Counter(m.topic for m in Recording(out).messages())
    first = Counter(m.topic for m in Recording(recorded).messages())
    assert again["/cam/image"] == first["/cam/image"]
    assert again["/arm/raw"] == first["/arm/raw"] and again["/arm/records"] >= first["/arm/records"]
