"""``check-config`` prints the resolved config as TOML that validates to the same config."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from importlib import resources

import pytest

from appliance import cli
from appliance import config as config_module

BUILT_IN = resources.files("appliance.data").joinpath("default.toml").read_text("utf-8")

OUTPUTS = """
[outputs.jsonl]
path = "-"
[outputs.mqtt]
url = "mqtt://127.0.0.1:1883"
mode = "json"
[outputs.opcua]
endpoint = "opc.tcp://127.0.0.1:4841"
security_policies = ["None"]
"""


def _printed(capsys, *argv: str) -> str:
    assert cli.main(["check-config", *argv]) == 0
    return capsys.readouterr().out


def _same(a: config_module.Config, b: config_module.Config) -> None:
    assert dataclasses.replace(a, source="") == dataclasses.replace(b, source="")


@pytest.mark.parametrize("cores", [0, 1])  # 1: every core rule of the built-in site applies
def test_the_printed_config_parses_and_validates_to_the_same_config(tmp_path, capsys, cores):
    text = BUILT_IN.replace("cores = 0 ", f"cores = {cores} ").replace(
        "[outputs.modbus]\n", "[outputs.modbus]\nblock_bases = [\"eye=1000\"]\n") + OUTPUTS
    source = tmp_path / "site.toml"
    source.write_text(text)
    printed = _printed(capsys, "--config", str(source))
    tomllib.loads(printed)  # valid TOML
    saved = tmp_path / "resolved.toml"
    saved.write_text(printed)
    original, again = config_module.load(source), config_module.load(saved)
    _same(original, again)
    if cores == 1:
        assert original.estimators["eye"].rate_hz == 10.0 and original.estimators["eye"].rate_rule
        assert "eye: 10 Hz, every 3 loop tick(s), process (1 core(s)" in printed
    # and once more: the resolved file resolves to itself
    assert _printed(capsys, "--config", str(saved)).split("\n\n", 1)[1] == printed.split("\n\n", 1)[1]


def test_the_built_in_site_round_trips_and_json_holds_the_same_tables(capsys):
    printed = _printed(capsys)
    _same(config_module.loads(printed), config_module.load(None))
    tables = json.loads(_printed(capsys, "--format", "json"))
    assert tables == tomllib.loads(printed)


def test_a_positional_config_file_still_works_with_a_warning(tmp_path, capsys):
    source = tmp_path / "site.toml"
    source.write_text(BUILT_IN)
    assert cli.main(["check-config", str(source)]) == 0
    captured = capsys.readouterr()
    assert "[estimators.eye]" in captured.out
    assert f"deprecated; use --config {source}" in captured.err
