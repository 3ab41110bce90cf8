"""Outputs the loop publishes to, chosen from one table by their config section
(``[outputs.<kind>]``) and imported only when a config names them: JSON lines, MQTT (Sparkplug B
or JSON) and OPC UA here; Modbus servers and serial sentences in ``firmware_bridge``. Every one
reads the published state (``state``); ``SETTINGS`` are sections that configure outputs but
publish nothing themselves."""

from __future__ import annotations

import importlib

from appliance.errors import ConfigError
from appliance.outputs.base import ApplianceInfo, Output

# output kind -> (module, config dataclass, output class)
OUTPUTS: dict[str, tuple[str, str, str]] = {
    "jsonl": ("appliance.outputs.jsonl", "JsonlConfig", "JsonlOutput"),
    "mqtt": ("appliance.outputs.mqtt", "MqttConfig", "MqttOutput"),
    "opcua": ("appliance.outputs.opcua", "OpcuaConfig", "OpcuaOutput"),
    "web": ("appliance.outputs.web", "WebConfig", "WebOutput"),
    "modbus_tcp": ("firmware_bridge.servers", "ModbusTcpConfig", "ModbusTcpOutput"),
    "modbus_tls": ("firmware_bridge.servers", "ModbusTlsConfig", "ModbusTlsOutput"),
    "modbus_rtu": ("firmware_bridge.servers", "ModbusRtuConfig", "ModbusRtuOutput"),
    "serial": ("firmware_bridge.sentences", "SerialConfig", "SerialOutput"),
}
# settings section -> (module, config dataclass): read by the outputs that use them
SETTINGS: dict[str, tuple[str, str]] = {
    "modbus": ("firmware_bridge.config", "ModbusConfig"),  # the register map of every server
}

__all__ = ["OUTPUTS", "SETTINGS", "ApplianceInfo", "Output", "config_class", "output_class"]


def _known() -> str:
    return ", ".join(sorted({*OUTPUTS, *SETTINGS}))


def config_class(kind: str) -> type:
    """The config dataclass of section ``[outputs.<kind>]``; ConfigError for an unknown kind."""
    if kind in OUTPUTS:
        module, name, _ = OUTPUTS[kind]
    elif kind in SETTINGS:
        module, name = SETTINGS[kind]
    else:
        raise ConfigError(f"outputs.{kind}: unknown output; allowed: {_known()}")
    return getattr(importlib.import_module(module), name)


def output_class(kind: str) -> type[Output] | None:
    """The output class for ``[outputs.<kind>]``; None for a settings section; ConfigError
    for an unknown kind."""
    if kind in SETTINGS:
        return None
    if kind not in OUTPUTS:
        raise ConfigError(f"outputs.{kind}: unknown output; allowed: {_known()}")
    module, _, name = OUTPUTS[kind]
    return getattr(importlib.import_module(module), name)
