"""State lives in the service's state directory, never the working directory."""

from __future__ import annotations

from pathlib import Path

from appliance.outputs.mqtt import MqttConfig
from appliance.statedir import state_directory, state_path


def test_systemd_state_directory_comes_first():
    env = {"STATE_DIRECTORY": "/var/lib/fieldsense:/var/lib/other", "XDG_STATE_HOME": "/x",
           "HOME": "/home/u"}
    assert state_directory(env) == Path("/var/lib/fieldsense")


def test_else_the_users_xdg_state_directory():
    assert state_directory({"XDG_STATE_HOME": "/home/u/st", "HOME": "/home/u"}) == \
        Path("/home/u/st/fieldsense")
    # a relative XDG_STATE_HOME is invalid (XDG base directory spec): the default is used
    assert state_directory({"XDG_STATE_HOME": "rel", "HOME": "/home/u"}) == \
        Path("/home/u/.local/state/fieldsense")


def test_relative_paths_go_under_the_state_directory_absolute_ones_stay():
    env = {"STATE_DIRECTORY": "/var/lib/fieldsense"}
    assert state_path("mqtt-buffer", env) == Path("/var/lib/fieldsense/mqtt-buffer")
    assert state_path("/data/buf", env) == Path("/data/buf")


def test_the_mqtt_buffer_default_is_under_the_state_directory(tmp_path, monkeypatch):
    """The output's store-and-forward file, opened with the default buffer_dir, lands in
    $STATE_DIRECTORY and nothing is written into the working directory."""
    from appliance.config import loads
    from appliance.daemon import Appliance

    work, state = tmp_path / "work", tmp_path / "state"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("STATE_DIRECTORY", str(state))
    assert MqttConfig().buffer_dir == "mqtt-buffer"
    config = loads('[site]\nname = "s"\n[devices.cam]\nurl = "sim://testcard?seed=1"\n'
                   '[estimators.scene_stats]\ncamera = "cam"\nrate_hz = 10\n'
                   '[outputs.mqtt]\nurl = "mqtt://127.0.0.1:9"\nreconnect_min_s = 30\n'
                   'reconnect_max_s = 30\n')
    appliance = Appliance(config)
    try:
        mqtt = next(o for o in appliance.outputs if type(o).__name__ == "MqttOutput")
        mqtt.start()
        try:
            assert (state / "mqtt-buffer" / "fieldsense-s.sqlite").is_file()
        finally:
            mqtt.close()
    finally:
        appliance.close()
    assert list(work.iterdir()) == []
