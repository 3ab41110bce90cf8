"""Outputs the loop publishes to: JSON lines, MQTT (Sparkplug B or JSON) and OPC UA here; Modbus
and serial in ``firmware_bridge``."""

from appliance.outputs.base import ApplianceInfo, Output

__all__ = ["ApplianceInfo", "Output"]
