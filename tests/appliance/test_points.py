"""The catalogue is the one source of names, types and units for Modbus, Sparkplug B and OPC UA."""

from __future__ import annotations

from appliance import config as config_module
from appliance.outputs import sparkplug
from appliance.outputs.opcua_space import VARIANTS, enum_strings
from appliance.outputs.points import AS_TIMESTAMP, points
from firmware_bridge.regmap import REGISTERS, map_for_config


def test_every_register_field_is_published_or_said_why_not():
    register_map = map_for_config(config_module.load(None))  # the built-in site: all estimators
    table = points(register_map.catalogue)
    for block in register_map.blocks:
        named = {p.name for p in table[block.name]}
        for fld in block.fields:
            short = fld.name.removeprefix(f"{block.name}.")
            assert short in named or short.startswith("reserved") or short in AS_TIMESTAMP, short
    assert set(sparkplug.DATATYPES) == set(VARIANTS) == set(REGISTERS)  # every register type


def test_sparkplug_births_carry_the_maps_names_types_units_and_ranges():
    register_map = map_for_config(config_module.load(None))
    table = points(register_map.catalogue)
    for block, pts in table.items():
        values = {p.name: None for p in pts}
        raw = (sparkplug.node_birth(1, 7, pts, values) if block == "system"
               else sparkplug.device_birth(1, 1, pts, values, None))
        topic = sparkplug.topic("g", "NBIRTH" if block == "system" else "DBIRTH", "e",
                                "" if block == "system" else block)
        birth = sparkplug.decode(topic, raw)
        names = set(birth.metrics) - {sparkplug.BD_SEQ, sparkplug.REBIRTH}
        assert names == {p.name for p in pts}
        for point in pts:
            props = birth.properties[point.name]
            assert props["engUnit"] == point.field.unit
            assert (props["engLow"], props["engHigh"]) == (point.field.low, point.field.high)
            if point.field.labels:
                assert props["labels"].split(",") == list(point.field.labels)
                assert enum_strings(point.field.labels) is not None  # OPC UA EnumStrings too
