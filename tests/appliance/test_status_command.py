"""`fieldsense status` against a running appliance's real Modbus TCP server."""

from __future__ import annotations

import argparse
import json

from appliance.commands import status
from tests.firmware_bridge.conftest import BASE_CONFIG, output, running, wait_for

SITE = BASE_CONFIG + """
[devices.cam2]
url = "sim://testcard?seed=2&fps=10"
[estimators.second]
type = "scene_stats"
camera = "cam2"
rate_hz = 10.0
[outputs.modbus_tcp]
port = 0
"""


def ask(tmp_path, port: int, *extra: str, config: str = SITE) -> argparse.Namespace:
    path = tmp_path / "site.toml"
    path.write_text(config)
    parser = argparse.ArgumentParser()
    status.add_arguments(parser)
    return parser.parse_args(["--config", str(path), "--port", str(port), *extra])


def test_status_prints_the_running_daemon(tmp_path, capsys):
    with running("", estimators=SITE) as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="the server")[1]
        wait_for(lambda: all(r.runs for r in appliance.loop.runners), what="both estimators")
        code = status.main(ask(tmp_path, port))
        text = capsys.readouterr().out
        assert status.main(ask(tmp_path, port, "--json")) in (0, 1)
        report = json.loads(capsys.readouterr().out, parse_constant=_not_strict)
        assert status.main(ask(tmp_path, port, "--format", "json")) in (0, 1)
        assert json.loads(capsys.readouterr().out, parse_constant=_not_strict)["map_matches"]
    assert code in (0, 1)  # running, or degraded while a device starts
    assert f"127.0.0.1:{port}" in text and "loop" in text and "Hz" in text
    assert "cam ok" in text and "cam2 ok" in text
    assert "scene_stats" in text and "second" in text and "valid" in text
    assert report["map_matches"] and report["system"]["devices"] == {"cam": "ok", "cam2": "ok"}
    scene = report["estimators"]["scene_stats"]
    assert scene["status"] == "valid" and 0 < scene["values"]["mean_r"] < 255
    assert report["system"]["target_rate"] == 30.0 and report["system"]["heartbeat"] > 0
    assert "rate rules of the config" in text and "  second: 10 Hz, worker inline" in text
    assert report["rates"]["estimators"]["second"]["rate_hz"] == 10.0


def _not_strict(word: str) -> None:
    raise AssertionError(f"status --json wrote {word}: not strict JSON")


def test_status_says_when_the_map_is_not_the_configs(tmp_path, capsys):
    with running("", estimators=SITE) as appliance:
        port = wait_for(lambda: output(appliance, "ModbusTcpOutput").address)[1]
        code = status.main(ask(tmp_path, port, config=BASE_CONFIG + "[outputs.modbus_tcp]\nport = 0\n"))
    text = capsys.readouterr().out
    assert code == status.WARNING
    assert "pass --config with the daemon's config" in text and "loop" in text


def test_status_of_no_daemon_names_the_address(tmp_path, capsys):
    from tests.firmware_bridge.conftest import free_port

    port = free_port()
    assert status.main(ask(tmp_path, port, "--timeout", "0.5")) == status.UNREACHABLE
    assert f"127.0.0.1:{port}" in capsys.readouterr().err
