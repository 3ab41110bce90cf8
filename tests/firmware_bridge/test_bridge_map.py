"""The register map: stable bases, built from declarations, documented, and the CLI."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest

from appliance import config as config_module
from appliance.errors import ConfigError
from appliance.estimator import CommandSpec, OutputSpec
from firmware_bridge.config import ModbusConfig
from firmware_bridge.encode import words
from firmware_bridge.mapdoc import to_json, to_markdown
from firmware_bridge.regmap import build_map, map_for_config

ROOT = Path(__file__).resolve().parents[2]
A = OutputSpec("a", "m", "float32", 0, 1, "a")
B = OutputSpec("b", "", "uint16", 0, 9, "b")


def _map(estimators, settings=None, commands=None):
    return build_map(estimators, ("cam",), settings, commands or {})


def test_docs_registers_md_is_up_to_date():
    expected = to_markdown(map_for_config(config_module.load()))
    actual = (ROOT / "docs" / "registers.md").read_text()
    assert actual == expected, "docs/registers.md is stale: fieldsense registers > docs/registers.md"


def test_adding_a_field_moves_no_other_block():
    before = _map({"x": ("illumination", (A,)), "y": ("shadow", (A,)), "z": ("illumination", (A,))})
    after = _map({"x": ("illumination", (A, B)), "y": ("shadow", (A, B)), "z": ("illumination", (A,))})
    assert [b.base for b in before.blocks] == [b.base for b in after.blocks] == [0, 1000, 1100, 2000]
    first = {f.name: f.address for f in before.fields()}
    second = {f.name: f.address for f in after.fields()}
    assert all(second[name] == address for name, address in first.items())
    assert second["x.b"] == first["x.a"] + 2


def test_fixed_bases_and_unlisted_types():
    settings = ModbusConfig(block_bases=("z=1500",))
    m = _map({"x": ("illumination", (A,)), "z": ("illumination", (A,)), "q": ("newtype", (A,))},
             settings)
    assert {b.name: b.base for b in m.blocks} == {"system": 0, "x": 1000, "z": 1500, "q": 8000}
    assert {c.name: c.address for c in m.commands}["z.enable"] == 9150


def test_a_kiosk_block_stays_put_when_objects_are_added():
    kiosk = _map({"eye": ("eye", (A,)), "visitor": ("visitor", (A,))})
    both = _map({"eye": ("eye", (A,)), "objects": ("objects", (A,)), "visitor": ("visitor", (A,))})
    assert kiosk.block("visitor").base == both.block("visitor").base == 7000
    assert both.block("objects").base == 6000


def test_bad_bases_are_config_errors():
    with pytest.raises(ValueError, match="multiple of 100"):
        ModbusConfig(block_bases=("x=150",))
    with pytest.raises(ConfigError, match="no estimator nope"):
        _map({"x": ("illumination", (A,))}, ModbusConfig(block_bases=("nope=300",)))
    too_big = tuple(OutputSpec(f"v{i}", "", "float32", 0, 1, "") for i in range(48))
    with pytest.raises(ConfigError, match="more than the 100"):
        _map({"x": ("illumination", too_big)})


def test_declared_commands_get_registers():
    command = CommandSpec("reset_origin", 1, 1, "reset the origin")
    m = _map({"ego": ("egomotion", (A,))}, commands={"ego": (command,)})
    names = {c.name: (c.address, c.low, c.high) for c in m.commands}
    assert names["ego.enable"] == (9400, 0, 1)
    assert names["ego.reset_origin"] == (9401, 1, 1)


def test_word_orders_and_saturation():
    assert words(1.0, "float32", "ABCD") == [0x3F80, 0x0000]
    assert words(1.0, "float32", "CDAB") == [0x0000, 0x3F80]
    assert words(None, "float32", "ABCD") == [0x7FC0, 0]
    assert words(0x12345678, "uint32", "ABCD") == [0x1234, 0x5678]
    assert words(0x12345678, "uint32", "CDAB") == [0x5678, 0x1234]
    assert words(-1, "int16", "ABCD") == [0xFFFF]
    assert words(70000, "uint16", "ABCD") == [0xFFFF]
    assert words(-5, "uint32", "ABCD") == [0, 0]


def _cli(*args: str) -> str:
    done = subprocess.run([sys.executable, "-m", "appliance.cli", *args], capture_output=True,
                          text=True, timeout=60, check=True)
    return done.stdout


def test_registers_cli_json_is_the_contract(tmp_path):
    path = tmp_path / "site.toml"
    path.write_text("""
[devices.cam]
url = "sim://testcard"
[estimators.front]
type = "scene_stats"
camera = "cam"
[outputs.modbus]
word_order = "CDAB"
block_bases = ["front=500"]
""")
    document = json.loads(_cli("registers", "--format", "json", "--config", str(path)))
    assert document["word_order"] == "CDAB"
    by_name = {r["name"]: r for r in document["registers"]}
    assert by_name["front.mean_r"] == {**by_name["front.mean_r"], "address": 506, "type": "float32",
                                       "unit": "DN", "table": "input+holding", "word_order": "CDAB"}
    assert by_name["system.heartbeat"]["address"] == 1
    assert by_name["system.appliance_state"]["address"] == 2
    assert by_name["system.device.cam.state"]["address"] == 40
    assert by_name["front.enable"]["address"] == 9050
    rows = list(csv.DictReader(io.StringIO(_cli("registers", "--format", "csv", "--config", str(path)))))
    assert {r["name"] for r in rows} == set(by_name)
    assert document == json.loads(to_json(map_for_config(config_module.load(path))))
