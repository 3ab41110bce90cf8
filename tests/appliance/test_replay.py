"""``fieldsense replay``: a recording through the daemon and loop; at --speed 0 the JSON lines are
a function of the recording alone."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest

from appliance.cli import main as cli_main
from appliance.recording.replay import replay
from tests.appliance.recording_site import DEVICES, record, record_process

SITE = DEVICES + """
[estimators.scene_stats]
camera = "cam"
rate_hz = 10.0

[estimators.egomotion]
stereo = "rig"
rate_hz = 10.0
worker = "process"

[estimators.gesture]
tracker = "arm"
rate_hz = 30.0
"""
ESTIMATORS = {"scene_stats", "egomotion", "gesture"}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    return record(tmp_path_factory.mktemp("replay"), SITE)[0]


def test_two_lockstep_replays_write_identical_lines_of_every_estimator(recorded, tmp_path):
    first, second = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    assert cli_main(["replay", str(recorded), "--speed", "0", "--jsonl", str(first)]) == 0
    figures = replay(recorded, jsonl=str(second), speed=0)
    assert first.read_bytes() == second.read_bytes()
    lines = [json.loads(line) for line in first.read_text().splitlines()]
    assert figures["lines"] == len(lines) > 0
    assert {line["estimator"] for line in lines} == ESTIMATORS
    times = [line["data_time"] for line in lines
             if line["estimator"] == "scene_stats" and line["data_time"] is not None]
    assert times
    assert times == sorted(times)  # the recorded capture times, in order


def test_jsonl_is_overwritten_and_another_config_picks_the_estimators(recorded, tmp_path):
    out = tmp_path / "r.jsonl"
    out.write_text("an older line\n")
    other = tmp_path / "other.toml"
    other.write_text('[estimators.scene_stats]\ncamera = "cam"\nrate_hz = 5.0\n')
    replay(recorded, config_path=str(other), jsonl=str(out), speed=0)
    lines = out.read_text().splitlines()
    assert lines and all(json.loads(line)["estimator"] == "scene_stats" for line in lines)


def test_a_recording_killed_with_sigkill_replays(tmp_path):
    out = tmp_path / "killed.mcap"
    process = record_process(tmp_path, SITE, out, "--duration", "60",
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not out.exists() or out.stat().st_size < 4_000_000):
            time.sleep(0.1)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    figures = replay(out, jsonl=str(tmp_path / "r.jsonl"), speed=0)
    assert figures["truncated"] and figures["lines"] > 0


def test_a_faster_replay_on_the_real_clock_plays_to_the_end(recorded, tmp_path):
    out = tmp_path / "fast.jsonl"
    figures = replay(recorded, jsonl=str(out), speed=4.0)
    assert figures["lines"] == len(out.read_text().splitlines()) > 0
