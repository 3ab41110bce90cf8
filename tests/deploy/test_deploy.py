"""The files in deploy/ as a site installs them: the systemd unit scored and verified by
systemd-analyze, the logrotate snippet run by logrotate against a running appliance."""

from __future__ import annotations

import getpass
import grp
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.system_tools import need_tool

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
UNIT = DEPLOY / "fieldsense.service"
EXPOSURE_LIMIT = 2.0  # the unit scores 1.8 ("OK") with systemd 252; see deploy/INSTALL.md


tool = need_tool  # skipped (CI: failed) when missing


def unit_settings() -> dict[str, list[str]]:
    settings: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        if "=" in line and not line.startswith(("#", "[")):
            key, value = line.split("=", 1)
            settings.setdefault(key, []).append(value)
    return settings


def test_unit_exposure_score_stays_ok():
    done = subprocess.run([tool("systemd-analyze"), "security", "--offline=true", str(UNIT)],
                          capture_output=True, text=True, timeout=60)
    score = re.search(r"Overall exposure level for fieldsense\.service: ([0-9.]+)", done.stdout)
    assert score is not None, done.stdout + done.stderr
    assert float(score.group(1)) <= EXPOSURE_LIMIT, done.stdout


def test_unit_verifies_with_no_unknown_setting(tmp_path):
    unit = tmp_path / "fieldsense.service"  # the executable exists once installed; /bin/true here
    unit.write_text(UNIT.read_text().replace("/opt/fieldsense/.venv/bin/fieldsense", "/bin/true"))
    done = subprocess.run([tool("systemd-analyze"), "verify", str(unit)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and not done.stderr.strip(), done.stderr


def test_unit_allows_the_devices_and_ports_the_example_config_uses():
    settings = unit_settings()
    allowed = {value.split()[0] for value in settings["DeviceAllow"]}
    native_uarts = {"char-ttyS", "char-ttyAMA", "char-ttymxc"}
    assert native_uarts | {"char-pts", "char-ttyUSB", "char-usb_device"} <= allowed
    assert settings["AmbientCapabilities"] == ["CAP_NET_BIND_SERVICE"]  # Modbus 502, 802
    assert settings["RuntimeDirectory"] == ["fieldsense"]  # /run/fieldsense
    assert settings["RestartPreventExitStatus"] == ["2"]  # what a configuration error exits with
    assert "ExecStartPre" not in settings  # its exit status would not count: restarts forever
    assert "AF_NETLINK" in settings["RestrictAddressFamilies"][0].split()  # USB hot-plug


def test_logrotate_snippet_rotates_a_running_appliance_with_whole_lines_in_order(tmp_path):
    """The snippet as installed, pointed at a temporary file, with this user for the appliance's
    and postrotate signalling this appliance directly instead of through systemctl."""
    logrotate = tool("logrotate")
    results, config = tmp_path / "results.jsonl", tmp_path / "site.toml"
    config.write_text(SITE.format(path=results))
    process = subprocess.Popen([sys.executable, "-m", "appliance.cli", "run", "--config", str(config)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    user, group = getpass.getuser(), grp.getgrgid(os.getgid()).gr_name
    snippet = (DEPLOY / "logrotate" / "fieldsense").read_text()
    snippet = snippet.replace("/var/lib/fieldsense/results.jsonl", str(results))
    snippet = snippet.replace("fieldsense fieldsense", f"{user} {group}")
    snippet = re.sub(r"systemctl reload .*", f"kill -HUP {process.pid}", snippet)
    (tmp_path / "logrotate.conf").write_text(snippet)
    try:
        assert wait_lines(results, 4)
        done = subprocess.run([logrotate, "--force", "--state", str(tmp_path / "state"),
                               str(tmp_path / "logrotate.conf")], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        assert wait_lines(results, 4)  # the appliance writes to the new file
    finally:
        process.send_signal(signal.SIGTERM)
        _out, err = process.communicate(timeout=60)
    assert process.returncode == 0, err
    rotated = results.with_name("results.jsonl.1")  # delaycompress: the newest stays plain
    lines = rotated.read_text().splitlines() + results.read_text().splitlines()
    ticks = [json.loads(line)["tick"] for line in lines]  # every line whole
    # no line twice, none out of order across the rotation (a tick whose camera frame was not
    # new publishes nothing, so ticks may skip; test_jsonl counts every line exactly)
    assert ticks == sorted(set(ticks))
    assert oct(results.stat().st_mode & 0o777) == "0o640"


SITE = """
[loop]
rate_hz = 20
[devices.cam]
url = "sim://testcard?seed=2&fps=20"
[estimators.scene_stats]
camera = "cam"
rate_hz = 20
[outputs.jsonl]
path = "{path}"
"""


def wait_lines(path: Path, count: int, timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().count("\n") >= count:
            return True
        time.sleep(0.1)
    return False
