"""The output interface: ``publish`` is called by the loop after every tick and must not block."""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from appliance.estimator import OutputSpec
from appliance.snapshot import Snapshot

if TYPE_CHECKING:
    from appliance.outputs.state import PublishedState


@dataclass(frozen=True, slots=True)
class ApplianceInfo:
    """What an output knows of the appliance: each estimator instance's type and declared
    outputs, the device names, the config, a way to send it commands (name, estimator, value),
    the published state the appliance keeps (None: an output built alone keeps its own),
    ``samples(device, consumer)``, which reads a device's newest sample without blocking (a
    tracker's records since that consumer's last read), and ``documents``: name -> text of what
    the appliance can describe of itself (``registers``: the register map's JSON, ``config``:
    the resolved config)."""

    estimators: Mapping[str, tuple[str, tuple[OutputSpec, ...]]]
    devices: tuple[str, ...]
    config: Any = None
    command: Callable[[str, str, int], None] | None = None
    state: PublishedState | None = None
    samples: Callable[[str, str], Any] | None = None
    documents: Mapping[str, Callable[[], str]] = field(default_factory=dict)

    @property
    def site(self) -> str:
        """The site's name (``site`` when there is no config)."""
        return self.config.site.name if self.config is not None else "site"

    def section(self, kind: str) -> Any:
        """The ``[outputs.<kind>]`` settings of the config, or None."""
        return self.config.outputs.get(kind) if self.config is not None else None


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

