"""``fieldsense fleet status`` against a real broker with a Sparkplug site and a JSON site."""

from __future__ import annotations

import json

from appliance.cli import main
from tests.appliance.broker import broker
from tests.appliance.test_mqtt import mqtt_section
from tests.firmware_bridge.conftest import BASE_CONFIG, output, running, wait_for

JSON_SITE = BASE_CONFIG.replace('name = "bridge-test"', 'name = "json-site"')


def test_fleet_status_lists_sparkplug_and_json_sites(tmp_path, capsys):
    with broker(tmp_path) as b:
        with running(mqtt_section(b.url, tmp_path / "buf-json", 'mode = "json"\n'),
                     JSON_SITE) as json_site:
            wait_for(lambda: output(json_site, "MqttOutput").publisher.sent >= 4, what="json data")
        # json-site is gone now (retained online = false); bridge-test runs Sparkplug
        with running(mqtt_section(b.url, tmp_path / "buf")) as appliance:
            mqtt = output(appliance, "MqttOutput")
            wait_for(lambda: mqtt.publisher.sent >= 6, what="sparkplug data")
            births = mqtt.publisher.connections
            code = main(["fleet", "status", "--broker", b.url, "--wait", "2.5", "--json"])
            rows = {r["site"]: r for r in json.loads(capsys.readouterr().out)}
            assert code == 1  # one site offline
            # the status tool heard data without births and asked for a rebirth
            assert mqtt.publisher.connections == births
            code = main(["fleet", "status", "--broker", b.url, "--wait", "1.5"])
            text = capsys.readouterr().out
    live, gone = rows["bridge-test"], rows["json-site"]
    assert live["online"] and live["mode"] == "sparkplug" and live["state"] == "running"
    assert live["estimators"] == {"scene_stats": "valid"} and live["loop_rate_hz"] > 0
    assert not gone["online"] and gone["mode"] == "json"
    assert gone["estimators"] == {"scene_stats": "valid"}
    assert "bridge-test" in text and "OFFLINE" in text and "2 site(s), 1 online" in text


def test_fleet_status_reports_an_unreachable_broker(tmp_path, capsys):
    from tests.appliance.broker import free_port

    code = main(["fleet", "status", "--broker", f"mqtt://127.0.0.1:{free_port()}", "--wait", "0.5"])
    assert code == 2 and "cannot reach the broker" in capsys.readouterr().err
