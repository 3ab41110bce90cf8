"""The output interface: ``publish`` is called by the loop after every tick and must not block."""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from appliance.estimator import OutputSpec
from appliance.snapshot import Snapshot


@dataclass(frozen=True, slots=True)
class ApplianceInfo:
    """What an output knows of the appliance: each estimator instance's type and declared
    outputs, the device names, and a way to send it commands (name, estimator, value);
    ``samples(device, consumer)`` reads a device's newest sample without blocking (a tracker's
    records since that consumer's last read); ``documents`` name -> text of what the appliance
    can describe of itself (``registers``: the register map's JSON, ``config``: the resolved
    config)."""

    estimators: Mapping[str, tuple[str, tuple[OutputSpec, ...]]]
    devices: tuple[str, ...]
    config: Any = None
    command: Callable[[str, str, int], None] | None = None
    samples: Callable[[str, str], Any] | None = None
    documents: Mapping[str, Callable[[], str]] = field(default_factory=dict)
    extras: Mapping[str, Any] = field(default_factory=dict)


class Output(ABC):
    def __init__(self, config: Any, info: ApplianceInfo) -> None:
        self.config = config
        self.info = info
        self.log = logging.getLogger(f"fieldsense.output.{type(self).__name__}")

    def start(self) -> None:
        """Open files, start servers."""

    @abstractmethod
    def publish(self, snapshot: Snapshot) -> None:
        """Take one tick's snapshot; must return at once."""

    def reopen(self) -> None:
        """Reopen files (SIGHUP, after log rotation); must return at once. Default: nothing."""

    def close(self) -> None:
        """Flush and stop; safe to call twice."""
