"""The page's view of the appliance: ``fieldsense status --json``'s content built from a snapshot.

The same names, labels and latched faults as the registers (the points MQTT and OPC UA publish),
so the page, ``GET /api/status`` and ``fieldsense status --json`` agree. Values that are not yet
measured are ``None`` (JSON ``null``), never NaN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from appliance.outputs.base import ApplianceInfo
from appliance.outputs.points import BlockValues, block_values, points
from appliance.outputs.state import FAULT_NAMES, Value, state_for
from appliance.snapshot import Snapshot


def fault_words(flags: int | None) -> list[str]:
    """The latched faults of a ``fault_flags`` word, in words."""
    flags = int(flags or 0)
    words = [text for bit, text in sorted(FAULT_NAMES.items()) if flags & bit]
    unknown = flags & ~sum(FAULT_NAMES)
    if unknown:
        words.append(f"other bits 0x{unknown:04x}")
    return words


def finite(value: Any) -> Any:
    """``value`` with every non-finite float (in lists and dicts too) replaced by None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def _label(fld: Value, value: float | int | None) -> Any:
    """A labelled field's value as its name (``2`` -> ``ok``), else the value."""
    if value is None or not fld.labels:
        return value
    prefix = f"{int(value)}="
    return next((text[len(prefix):] for text in fld.labels if text.startswith(prefix)), int(value))


class StatusView:
    """Reads the appliance's published state (latched faults, sequences: the same as every other
    output's); ``report()`` is thread-safe reading of the last tick's."""

    def __init__(self, info: ApplianceInfo) -> None:
        self.state, self._own = state_for(info)
        self.catalogue = self.state.catalogue
        self._points = points(self.catalogue)
        self._fields = {block: {p.name: p.field for p in pts} for block, pts in self._points.items()}
        self.types = {name: kind for name, (kind, _) in info.estimators.items()}

    def update(self, snapshot: Snapshot) -> None:
        if self._own:  # built alone (tests): nobody else publishes into it
            self.state.publish(snapshot)

    def report(self) -> dict[str, Any] | None:
        """The status report of the latest tick (None before the first)."""
        state = self.state.state
        if state.snapshot is None:
            return None
        blocks = block_values(state, self.catalogue, self._points, self.state.map_id)
        map_id = self.state.map_id
        report: dict[str, Any] = {
            "address": "web", "map_matches": True, "map_id": map_id, "expected_map_id": map_id,
            "system": self._system(blocks["system"]),
            "estimators": {name: self._estimator(name, values)
                           for name, values in blocks.items() if name != "system"},
        }
        report["system"]["faults"] = fault_words(report["system"].get("fault_flags"))
        return finite(report)

    def _system(self, block: BlockValues) -> dict[str, Any]:
        fields = self._fields["system"]
        named: dict[str, Any] = {}
        for name, value in block.values.items():
            if name.startswith("device."):
                _, device, what = name.split(".", 2)
                if what == "state":
                    named.setdefault("devices", {})[device] = _label(fields[name], value)
                continue
            named[name] = _label(fields[name], value)
        return named

    def _estimator(self, name: str, block: BlockValues) -> dict[str, Any]:
        fields = self._fields[name]
        values = dict(block.values)
        quality = values.pop("quality", None)
        sequence = values.pop("sequence", None)
        status = values.pop("status", None)
        return {
            "type": self.types.get(name, name),
            "status": _label(fields["status"], status) if "status" in fields else None,
            "quality": quality / 1000.0 if quality is not None else None,
            "data_time": block.data_time,
            "sequence": sequence,
            "values": {k: _label(fields[k], v) for k, v in values.items()},
        }
