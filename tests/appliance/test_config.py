"""Config validation: each kind of error names the key path, the bad value and what is allowed."""

from __future__ import annotations

import subprocess
import sys

import pytest

from appliance import config as config_module
from appliance.errors import ConfigError

GOOD = """
[site]
name = "t"
latitude = 57.0
longitude = 9.9
[loop]
rate_hz = 30
[devices.cam]
url = "sim://testcard?seed=1"
[estimators.scene_stats]
camera = "cam"
rate_hz = 10
[outputs.jsonl]
path = "-"
"""


def problems(text: str) -> list[str]:
    with pytest.raises(ConfigError) as info:
        config_module.loads(text, source="test.toml")
    return info.value.problems


def test_good_config_resolves():
    config = config_module.loads(GOOD)
    estimator = config.estimators["scene_stats"]
    assert estimator.divisor == 3
    assert estimator.devices == {"camera": "cam"}
    assert config.devices["cam"].kind == "camera"
    assert config.outputs["jsonl"].path == "-"


def test_builtin_default_is_valid():
    config = config_module.load(None)
    assert config.estimators and config.devices


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[nonsense]\n", "nonsense: unknown section"),
        ("[site]\ncolour = 1\n", "site.colour: unknown key"),
        ("[site]\nlatitude = 91.0\n", "site.latitude: 91.0 is above the maximum 90"),
        ("[site]\nlatitude = 'north'\n", "site.latitude: 'north' is not a number"),
        ("[site]\ntimezone = 'Mars/Olympus'\n", "timezone 'Mars/Olympus' is not an IANA"),
        ("[loop]\noverrun = 'panic'\n", "loop.overrun: 'panic' is not one of 'skip', 'restart'"),
        ("[devices.cam]\n", "devices.cam.url: required"),
        ("[devices.cam]\nurl = 'warp://x'\n", "unknown device scheme 'warp'"),
        ("[devices.cam]\nurl = 'sim://testcard?colour=1'\n", "unknown option(s) colour"),
        ("[devices.cam]\nurl = 'sim://testcard?seed=-3'\n", "option seed='-3' is invalid"),
        ("[devices.cam]\nurl = 'sim://nowhere'\n", "unknown scenario 'nowhere'"),
        ("[estimators.magic]\n", "estimators.magic.type: unknown estimator type 'magic'"),
        ("[estimators.scene_stats]\n", "estimators.scene_stats.camera: required"),
        ("[estimators.scene_stats]\ncamera = 'ghost'\n", "no device 'ghost'"),
        ("[estimators.scene_stats]\ncamera = 'cam'\nrate_hz = 7\n[devices.cam]\n"
         "url = 'sim://testcard'\n", "rate_hz: 7 does not divide the loop rate 30.0"),
        ("[estimators.scene_stats]\ncamera = 'cam'\nstride = 0\n[devices.cam]\n"
         "url = 'sim://testcard'\n", "estimators.scene_stats.stride: 0 is below the minimum 1"),
        ("[outputs.telepathy]\n", "outputs.telepathy: unknown output"),
        ("[outputs.jsonl]\nqueue_size = 'big'\n", "outputs.jsonl.queue_size: 'big' is not an integer"),
        ("[site\n", "not valid TOML"),
    ],
)
def test_each_error_names_key_and_value(text, expected):
    found = problems(text)
    assert any(expected in p for p in found), found


def test_wrong_device_kind_is_named():
    text = """
[devices.rig]
url = "sim://testcard-stereo"
[estimators.scene_stats]
camera = "rig"
"""
    assert any("device 'rig' is a stereo, scene_stats needs a camera" in p for p in problems(text))


def test_all_problems_reported_together():
    found = problems("[site]\nlatitude = 100.0\n[loop]\nrate_hz = -1\n")
    assert len(found) == 2


def test_config_is_frozen():
    config = config_module.loads(GOOD)
    with pytest.raises(AttributeError):
        config.loop.rate_hz = 1.0


def test_check_config_cli(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text(GOOD)
    done = subprocess.run([sys.executable, "-m", "appliance.cli", "check-config", str(good)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "[estimators.scene_stats]" in done.stdout and "every 3 loop tick" in done.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text("[loop]\nrate_hz = 'fast'\n")
    done = subprocess.run([sys.executable, "-m", "appliance.cli", "check-config", str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "loop.rate_hz: 'fast' is not a number" in done.stderr
    assert str(bad) in done.stderr


def test_deploy_example_documents_a_valid_config():
    from pathlib import Path

    example = Path(__file__).parents[2] / "deploy" / "fieldsense.example.toml"
    config = config_module.load(example)
    assert "scene_stats" in config.estimators and "jsonl" in config.outputs


def test_missing_vendor_library_leaves_the_appliance_running(monkeypatch):
    from appliance.daemon import Appliance
    from drivers import BACKENDS, DeviceState
    from tests.helpers import wait_for

    monkeypatch.setitem(BACKENDS, "oak", ("drivers.no_such_vendor_sdk", "open_oak"))
    text = GOOD + '[devices.oak]\nurl = "oak://?stream=color"\n' \
        '[estimators.oak_stats]\ntype = "scene_stats"\ncamera = "oak"\n'
    config = config_module.loads(text)
    assert "not available" in config.devices["oak"].unavailable
    with Appliance(config) as appliance:
        oak = appliance.devices["oak"]
        assert wait_for(lambda: oak.status().state == DeviceState.FAILED)
        assert "oak:// backend is not available" in oak.status().last_error
        appliance.run(max_ticks=3)
        assert appliance.loop.runners[1].last_result.status.name == "NO_DATA"


def test_check_config_lists_every_problem_in_one_run(tmp_path):
    text = GOOD.replace("latitude = 57.0", "latitude = nan").replace("rate_hz = 30", "rate_hz = nan") + f"""
retry_initial_s = 40.0
[outputs.modbus]
block_bases = ["nowhere=1200"]
[outputs.serial]
port = "pty"
estimators = ["ghost"]
[outputs.modbus_tcp]
port = 5802
[outputs.modbus_tls]
port = 5802
bind = "127.0.0.1"
cert = "{tmp_path / 'missing.pem'}"
key = "{tmp_path}"
ca = "{tmp_path / 'ca.pem'}"
""".replace("\nretry_initial_s", "\n[devices.cam2]\nurl = \"sim://testcard?seed=2\"\nretry_initial_s")
    found = "\n".join(problems(text))
    for expected in ("site.latitude: nan is not a finite number", "loop.rate_hz: nan",
                     "devices.cam2: retry_initial_s (40) is longer than retry_max_s (30)",
                     "outputs.modbus.block_bases: no estimator 'nowhere'",
                     "outputs.serial.estimators: no estimator 'ghost'",
                     "outputs.modbus_tls.cert", "no such file", "outputs.modbus_tls.key",
                     "not a file", "outputs.modbus_tls.ca",
                     "outputs.modbus_tls.port: 5802 is also outputs.modbus_tcp.port"):
        assert expected in found, (expected, found)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    run = subprocess.run([sys.executable, "-m", "appliance.cli", "check-config", str(path)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
    assert "nowhere" in run.stderr and "5802" in run.stderr and "nan" in run.stderr


def test_deploy_example_commented_mqtt_and_opcua_sections_are_valid():
    from pathlib import Path

    example = Path(__file__).parents[2] / "deploy" / "fieldsense.example.toml"
    text, section = example.read_text(), None
    kept = []
    for line in text.splitlines():
        if line.startswith("# [outputs."):
            section = line[2:].strip()
            kept.append(section)
        elif section and line.startswith("# ") and "=" in line.split("#")[1]:
            kept.append(line[2:])
        elif not line.startswith("#"):
            section = None
    wanted = "\n".join(kept[kept.index("[outputs.mqtt]"):])
    config = config_module.loads(wanted)
    assert config.outputs["mqtt"].url.startswith("mqtts://")
    assert config.outputs["opcua"].security_policies == ("Basic256Sha256_SignAndEncrypt",)


DEGRADED = """
[loop]
rate_hz = 30
cores = {cores}
[devices.cam]
url = "sim://testcard?seed=1&fps=30"
[estimators.scene_stats]
camera = "cam"
rate_hz = 15
rate_hz_at_cores = {{ 1 = 5.0, 2 = 10.0 }}
[estimators.other]
type = "scene_stats"
camera = "cam"
rate_hz = 6
rate_hz_at_cores = {{ 1 = 10.0 }}
"""


@pytest.mark.parametrize("cores, rate, divisor", [(1, 5.0, 6), (2, 10.0, 3), (3, 15.0, 2)])
def test_rate_rules_lower_the_declared_rate_on_smaller_machines(cores, rate, divisor):
    config = config_module.loads(DEGRADED.format(cores=cores))
    spec = config.estimators["scene_stats"]
    assert (spec.rate_hz, spec.divisor, spec.declared_rate_hz) == (rate, divisor, 15.0)
    if rate < 15.0:
        wanted = f"{cores} core(s) (loop.cores = {cores}): {rate:g} Hz instead of 15 Hz"
        assert spec.rate_rule.startswith(wanted)
    else:
        assert spec.rate_rule == ""
    other = config.estimators["other"]  # a rule never raises a rate
    assert (other.rate_hz, other.rate_rule) == (6.0, "")
    described = config_module.describe_config(config)
    assert (f": {rate:g} Hz, every {divisor} loop tick(s), inline (" in described) == (rate < 15)


def test_rate_rules_follow_the_detected_cores_by_default():
    import os

    config = config_module.loads(DEGRADED.format(cores=0))
    detected = len(os.sched_getaffinity(0))
    assert config.loop.available_cores() == detected
    expected = {1: 5.0, 2: 10.0}.get(detected, 15.0)
    assert config.estimators["scene_stats"].rate_hz == expected
    assert ("(detected)" in config.estimators["scene_stats"].rate_rule) == (expected < 15.0)


@pytest.mark.parametrize("rule, expected", [
    ('{ 0 = 5.0 }', "estimators.scene_stats.rate_hz_at_cores.0: not a core count"),
    ('{ one = 5.0 }', "estimators.scene_stats.rate_hz_at_cores.one: not a core count"),
    ('{ 1 = 7.0 }', "estimators.scene_stats.rate_hz_at_cores.1: 7.0 does not divide the loop rate"),
    ('5.0', "estimators.scene_stats.rate_hz_at_cores: expected a table"),
])
def test_bad_rate_rules_are_named(rule, expected):
    text = DEGRADED.format(cores=1).replace("{ 1 = 5.0, 2 = 10.0 }", rule)
    with pytest.raises(ConfigError) as info:
        config_module.loads(text)
    assert any(p.startswith(expected) for p in info.value.problems), info.value.problems


def test_a_lowered_rate_is_logged_at_start_up_runs_and_shows_in_status(caplog):
    from appliance.clock import SimClock
    from appliance.daemon import Appliance
    from appliance.statusline import render

    config = config_module.loads(DEGRADED.format(cores=1))
    seen = []
    with caplog.at_level("WARNING", logger="fieldsense.daemon"):
        appliance = Appliance(config, clock=SimClock(), tick_hooks=[seen.append])
    warned = [r.getMessage() for r in caplog.records]
    assert any("estimator scene_stats runs at a declared lower rate: 1 core(s)" in m for m in warned)
    assert not any("estimator other" in m for m in warned)
    with appliance:
        appliance.run(max_ticks=60)
        runners = {r.name: r for r in appliance.loop.runners}
    assert runners["scene_stats"].runs == 10  # 5 Hz for 2 s of 30 Hz ticks
    stats = {e.name: e for e in seen[-1].system.estimators}
    assert stats["scene_stats"].rate_rule == config.estimators["scene_stats"].rate_rule
    assert "scene_stats (lower rate):" in render(seen[-1]) and "other (lower rate)" not in render(seen[-1])


DEVICE_RULES = """
[loop]
cores = {cores}
[devices.cam]
url = "sim://testcard?seed=1&fps=30&faults=stall@5:1"
fps_at_cores = {{ 1 = 10.0 }}
[devices.plain]
url = "sim://testcard?seed=2"
fps_at_cores = {{ 2 = 6.0 }}
[devices.slow]
url = "sim://testcard?fps=3"
fps_at_cores = {{ 1 = 10.0 }}
"""


def test_device_rules_lower_a_url_frame_rate_on_smaller_machines():
    one = config_module.loads(DEVICE_RULES.format(cores=1)).devices
    assert one["cam"].url == "sim://testcard?seed=1&faults=stall@5:1&fps=10"
    assert one["cam"].rate_rule.startswith("1 core(s) (loop.cores = 1): 10 fps instead of 30 fps")
    assert one["plain"].url == "sim://testcard?seed=2&fps=6"  # no fps written: the rule adds one
    assert "instead of its default fps" in one["plain"].rate_rule
    assert one["slow"].url == "sim://testcard?fps=3" and one["slow"].rate_rule == ""  # never raised
    three = config_module.loads(DEVICE_RULES.format(cores=3)).devices
    assert all(d.rate_rule == "" for d in three.values())
    assert three["cam"].url == "sim://testcard?seed=1&fps=30&faults=stall@5:1"


def test_a_bad_device_rule_is_named():
    text = DEVICE_RULES.format(cores=1).replace("{ 1 = 10.0 }", "{ 1 = -2 }", 1)
    with pytest.raises(ConfigError) as info:
        config_module.loads(text)
    assert "devices.cam.fps_at_cores.1: -2 is not a positive frame rate" in info.value.problems


def test_a_lowered_frame_rate_is_logged_and_the_device_runs_at_it(caplog):
    from appliance.clock import SimClock
    from appliance.daemon import Appliance

    config = config_module.loads(DEVICE_RULES.format(cores=1))
    with caplog.at_level("WARNING", logger="fieldsense.daemon"):
        appliance = Appliance(config, clock=SimClock())
    try:
        assert appliance.devices["cam"].scene.fps == 10.0
    finally:
        appliance.close()
    warned = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("device cam runs at a declared lower frame rate: 1 core(s)") for m in warned)
    assert "# 1 core(s)" in config_module.describe_config(config)


def test_site_time_starts_a_demo_clock_at_the_local_time_given():
    from datetime import datetime
    from zoneinfo import ZoneInfo

    now = datetime(2026, 12, 25, 2, 0, tzinfo=ZoneInfo("UTC")).timestamp()  # night in Copenhagen
    site = config_module.loads('[site]\ntimezone = "Europe/Copenhagen"\nsite_time = "11:30"\n').site
    start = datetime.fromtimestamp(now + site.clock_offset_s(now), ZoneInfo("Europe/Copenhagen"))
    assert (start.date().isoformat(), start.hour, start.minute) == ("2026-12-25", 11, 30)
    dated = config_module.loads('[site]\ntimezone = "Europe/Copenhagen"\n'
                                'site_time = "2026-06-21T10:00"\n').site
    assert now + dated.clock_offset_s(now) == datetime(2026, 6, 21, 8, 0, tzinfo=ZoneInfo("UTC")).timestamp()
    assert config_module.loads("[site]\n").site.clock_offset_s(now) == 0.0  # a real site: real time


def test_a_bad_site_time_is_named():
    assert any("site_time: '25:00' is not HH:MM" in p for p in problems('[site]\nsite_time = "25:00"\n'))


def test_a_site_time_runs_the_appliance_on_a_daylight_clock_and_the_status_line_shows_it():
    from appliance.clock import RealClock
    from appliance.daemon import Appliance
    from appliance.statusline import site_clock

    assert config_module.load(None).site.site_time  # the built-in demo site has one
    config = config_module.loads(GOOD.replace('name = "t"', 'name = "t"\ntimezone = "Europe/Copenhagen"\n'
                                              'site_time = "2026-06-21T10:00"'))
    appliance = Appliance(config)
    try:
        assert isinstance(appliance.clock, RealClock)
        snapshot = type("S", (), {"wall": appliance.clock.wall()})()
        assert site_clock(snapshot, config.site.timezone).startswith("site time 10:0")
    finally:
        appliance.close()
