"""``fieldsense run`` as a subprocess: JSON-lines results at the configured rates, clean exits."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

CONFIG = """
[site]
name = "e2e"
[loop]
rate_hz = 30
[devices.cam]
url = "sim://testcard?seed=2&fps=30"
[devices.oak]
url = "sim://testcard?seed=3&fps=15&transport=depthai"
[estimators.scene_stats]
camera = "cam"
rate_hz = 10
[estimators.oak_stats]
type = "scene_stats"
camera = "oak"
rate_hz = 5
[outputs.jsonl]
path = "{path}"
system_interval_s = 0.5
"""


def start(tmp_path, extra_args=()):
    results = tmp_path / "results.jsonl"
    config = tmp_path / "site.toml"
    config.write_text(CONFIG.format(path=results))
    process = subprocess.Popen(
        [sys.executable, "-m", "appliance.cli", "run", "--config", str(config), *extra_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ},
    )
    return process, results


def records(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_run_for_a_duration_writes_results_at_configured_rates(tmp_path):
    process, results = start(tmp_path, ["--duration", "4"])
    _out, err = process.communicate(timeout=120)
    assert process.returncode == 0, err
    lines = records(results)
    by_name = {}
    for record in lines:
        if record["type"] == "result":
            by_name.setdefault(record["estimator"], []).append(record)
    overruns = [r for r in lines if r["type"] == "system"][-1]["overruns"]
    for name, divisor in (("scene_stats", 3), ("oak_stats", 6)):
        ticks = [r["tick"] for r in by_name[name]]
        assert len(ticks) >= 3, (name, ticks)
        # runs on its own grid of loop slots; a run whose slot was skipped by an overrun
        # happens at the next tick instead, so each overrun moves at most one run off it
        off_grid = [t for t in ticks if t % divisor]
        assert len(off_grid) <= overruns, (name, ticks, overruns)
    valid = [r for r in by_name["scene_stats"] if r["status"] == "valid"]
    assert valid and 0 < valid[-1]["values"]["mean_r"] < 255
    assert valid[-1]["data_time"] == pytest.approx(time.time(), abs=120)
    assert any(r["type"] == "system" and r["devices"]["cam"] == "ok" for r in lines)
    assert "stopped after" in err


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signals_stop_cleanly(tmp_path, signum):
    process, results = start(tmp_path)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (results.exists() and results.read_text().count("\n") > 3):
        time.sleep(0.1)
    process.send_signal(signum)
    _out, err = process.communicate(timeout=60)
    assert process.returncode == 0, err
    assert f"signal {signal.Signals(signum).name}: stopping" in err
    assert all(line.endswith("}") for line in results.read_text().splitlines())  # whole records


def test_bad_config_exits_2_with_the_problem(tmp_path):
    config = tmp_path / "bad.toml"
    config.write_text("[devices.cam]\nurl = 'sim://testcard?fps=fast'\n")
    done = subprocess.run([sys.executable, "-m", "appliance.cli", "run", "--config", str(config)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "devices.cam.url" in done.stderr and "fps='fast'" in done.stderr


def test_json_logs(tmp_path):
    process, _ = start(tmp_path, ["--duration", "1", "--log-format", "json"])
    _out, err = process.communicate(timeout=120)
    assert process.returncode == 0, err
    entries = [json.loads(line) for line in err.splitlines() if line.startswith("{")]
    assert any(e["logger"] == "fieldsense.run" and "stopped after" in e["message"] for e in entries)
    assert all({"time", "level", "logger", "message"} <= set(e) for e in entries)


def test_sighup_reopens_the_results_file_after_logrotate_renamed_it(tmp_path):
    process, results = start(tmp_path)
    rotated = tmp_path / "results.jsonl.1"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (results.exists() and results.read_text().count("\n") > 3):
            time.sleep(0.1)
        os.rename(results, rotated)  # logrotate, create mode
        process.send_signal(signal.SIGHUP)
        while time.monotonic() < deadline and not (results.exists() and results.read_text().count("\n") > 3):
            time.sleep(0.1)
    finally:
        process.send_signal(signal.SIGTERM)
        _out, err = process.communicate(timeout=60)
    assert process.returncode == 0, err
    assert "SIGHUP: reopening output files" in err
    old, new = records(rotated), records(results)
    assert old and new
    ticks = [r["tick"] for r in old + new if r.get("estimator") == "scene_stats"]
    assert ticks == sorted(set(ticks))  # no line twice, none out of order across the rotation
