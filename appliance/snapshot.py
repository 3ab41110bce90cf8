"""What the loop reports each tick: the system status and the results published."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum

from appliance.estimator import Result, Status
from drivers.base import DeviceStatus


class ApplianceState(IntEnum):
    """Published in the system block."""

    STARTING = 0
    RUNNING = 1
    DEGRADED = 2  # a device is not OK or an estimator is failing
    STOPPING = 3


@dataclass(frozen=True, slots=True)
class EstimatorStats:
    """Per-estimator counters; latencies in milliseconds."""

    name: str
    enabled: bool
    runs: int
    errors: int
    last_ms: float
    mean_ms: float
    p99_ms: float
    status: Status
    last_error: str = ""
    rate_rule: str = ""  # why it runs below its declared rate (config rate_hz_at_cores), or ""


@dataclass(frozen=True, slots=True)
class SystemStatus:
    """Loop figures: measured tick rate (Hz), tick times and jitter (ms) over the recent window."""

    state: ApplianceState
    ticks_run: int  # ticks executed since the loop started (the heartbeat)
    uptime_s: float
    rate_hz: float
    target_rate_hz: float
    worst_tick_ms: float
    p99_tick_ms: float
    jitter_p99_ms: float
    overruns: int
    skipped_ticks: int
    estimator_errors: int
    devices: tuple[DeviceStatus, ...]
    estimators: tuple[EstimatorStats, ...]
    # fault counters by name (clock steps, outputs' and devices' own counters; see Loop.counters)
    counters: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Snapshot:
    """One tick: ``published`` holds the results produced this tick, ``latest`` every
    estimator's most recent result. ``wall`` is epoch seconds."""

    slot: int  # the schedule slot of this tick (ticks skipped after overruns count too)
    wall: float
    system: SystemStatus
    published: Mapping[str, Result] = field(default_factory=dict)
    latest: Mapping[str, Result] = field(default_factory=dict)
