"""Device backends, chosen by URL scheme from one table and imported only when asked for."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from appliance.errors import DeviceUrlError, DriverNotAvailableError
from drivers.base import (
    Camera,
    Device,
    DeviceState,
    DeviceStatus,
    StereoCamera,
    Supervision,
    Tracker,
)
from drivers.samples import DeviceKind, Frame, StereoFrame, TrackerBatch, TrackerRecord
from drivers.url import DeviceUrl

# scheme -> (module, factory). A factory takes (DeviceUrl, **kwargs) and returns a Device.
BACKENDS: dict[str, tuple[str, str]] = {
    "file": ("drivers.file", "FileCamera"),
    "cv": ("drivers.opencv", "OpenCVCamera"),
    "oak": ("drivers.oak", "open_oak"),
    "sim": ("simulator.devices", "open_sim"),
    "fastrak": ("drivers.fastrak", "FastrakTracker"),
    "mcap": ("drivers.replay", "open_replay"),  # a device of a recording (fieldsense record)
}

__all__ = [
    "BACKENDS",
    "Camera",
    "Device",
    "DeviceKind",
    "DeviceState",
    "DeviceStatus",
    "DeviceUrl",
    "Frame",
    "StereoCamera",
    "StereoFrame",
    "Supervision",
    "Tracker",
    "TrackerBatch",
    "TrackerRecord",
    "backend_for",
    "open_device",
]


def backend_for(scheme: str) -> Callable[..., Device]:
    """Import and return the factory for ``scheme``; unknown or unavailable backends raise."""
    try:
        module_name, attribute = BACKENDS[scheme]
    except KeyError:
        raise DeviceUrlError(
            f"unknown device scheme {scheme!r}; known: {', '.join(sorted(BACKENDS))}"
        ) from None
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise DriverNotAvailableError(
            f"{scheme}:// backend is not available here ({module_name}: {exc})"
        ) from exc
    return getattr(module, attribute)


def open_device(url: str | DeviceUrl, **kwargs: Any) -> Device:
    """Build the device for ``url`` (not started: call ``start()`` or use ``with``)."""
    parsed = url if isinstance(url, DeviceUrl) else DeviceUrl.parse(url)
    return backend_for(parsed.scheme)(parsed, **kwargs)
