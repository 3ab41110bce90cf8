"""Soak: the appliance on the simulated clock for hours of appliance time, watched for growth.

Every ``sample_minutes`` of simulated time it records the process's resident memory, the real
time a tick costs, and the error counters; at the end it reports memory growth, tick-time drift
(last window against the first) and the counts.
"""

from __future__ import annotations

import os
import resource
import statistics
import time
from dataclasses import dataclass, field
from typing import Any

from appliance.clock import SimClock
from appliance.config import Config
from appliance.daemon import Appliance
from appliance.status import Snapshot

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    """Resident set size of this process, MiB."""
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * PAGE / 2**20


@dataclass
class Window:
    sim_hours: float
    rss_mb: float
    tick_ms_median: float
    tick_ms_p99: float
    ticks: int
    estimator_errors: int
    device_errors: int
    overruns: int


@dataclass
class SoakWatch:
    """Tick hook: real time per tick and periodic samples."""

    clock: SimClock
    sample_s: float
    windows: list[Window] = field(default_factory=list)
    _last_real: float | None = None
    _costs: list[float] = field(default_factory=list)
    _next_sample: float = 0.0

    def on_tick(self, snapshot: Snapshot) -> None:
        real = time.perf_counter()
        if self._last_real is not None:
            self._costs.append(real - self._last_real)
        self._last_real = real
        now = self.clock.now()
        if now >= self._next_sample and self._costs:
            self._next_sample = now + self.sample_s
            self.windows.append(self._window(now, snapshot))
            self._costs = []

    def _window(self, now: float, snapshot: Snapshot) -> Window:
        costs = sorted(self._costs)
        system = snapshot.system
        return Window(
            sim_hours=now / 3600, rss_mb=rss_mb(),
            tick_ms_median=statistics.median(costs) * 1e3,
            tick_ms_p99=costs[min(len(costs) - 1, int(0.99 * len(costs)))] * 1e3,
            ticks=system.tick, estimator_errors=system.estimator_errors,
            device_errors=sum(d.errors for d in system.devices), overruns=system.overruns,
        )


def soak(config: Config, hours: float, sample_minutes: float = 10.0) -> dict[str, Any]:
    """Run ``config`` for ``hours`` of simulated time; returns the figures."""
    clock = SimClock()
    watch = SoakWatch(clock, sample_minutes * 60.0)
    began = time.perf_counter()
    with Appliance(config, clock=clock, tick_hooks=[watch.on_tick]) as appliance:
        appliance.run(duration=hours * 3600.0)
        system = appliance.loop.system_status()
    real_s = time.perf_counter() - began
    windows = watch.windows
    settled = windows[1] if len(windows) > 2 else windows[0]  # after start-up allocations
    last = windows[-1]
    return {
        "sim_hours": hours,
        "real_s": real_s,
        "speedup": hours * 3600.0 / real_s,
        "ticks": system.tick,
        "rss_start_mb": settled.rss_mb,
        "rss_end_mb": last.rss_mb,
        "rss_growth_mb": last.rss_mb - settled.rss_mb,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "tick_ms_first": settled.tick_ms_median,
        "tick_ms_last": last.tick_ms_median,
        "tick_drift_pct": 100.0 * (last.tick_ms_median / settled.tick_ms_median - 1.0)
        if settled.tick_ms_median > 0 else 0.0,
        "estimator_errors": system.estimator_errors,
        "device_errors": sum(d.errors for d in system.devices),
        "overruns": system.overruns,
        "windows": [vars(w) for w in windows],
    }
