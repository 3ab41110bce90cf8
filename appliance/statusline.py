"""The live status line shown while the daemon runs on a terminal."""

from __future__ import annotations

import logging
import shutil
import sys
from datetime import datetime
from typing import TextIO
from zoneinfo import ZoneInfo

from appliance.clock import Clock
from appliance.estimator import Result
from appliance.snapshot import Snapshot


def summarise(result: Result, limit: int = 3) -> str:
    values = list(result.values.items())[:limit]
    text = " ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in values)
    return f"{result.status.name.lower()}" + (f" {text}" if text else "")


def site_clock(snapshot: Snapshot, zone: str) -> str:
    """The site's local time of ``snapshot`` (a demo site's clock, ``[site] site_time``)."""
    return "site time " + datetime.fromtimestamp(snapshot.wall, ZoneInfo(zone)).strftime("%H:%M:%S")


def render(snapshot: Snapshot, clock_text: str = "") -> str:
    system = snapshot.system
    parts = [clock_text] if clock_text else []
    parts += [f"{system.state.name.lower()} {system.rate_hz:5.1f}/{system.target_rate_hz:g} Hz",
             f"worst {system.worst_tick_ms:5.1f} ms", f"overruns {system.overruns}"]
    lowered = {e.name for e in system.estimators if e.rate_rule}
    for name, result in snapshot.latest.items():
        parts.append(f"{name}{' (lower rate)' if name in lowered else ''}: {summarise(result)}")
    parts.append("devices " + " ".join(f"{d.name}={d.state.name.lower()}" for d in system.devices))
    return " | ".join(parts)


class StatusLine:
    """Tick hook that redraws one line on ``stream`` every ``interval`` seconds, and a logging
    filter that clears the line before a log record is printed."""

    def __init__(self, clock: Clock, interval: float, stream: TextIO | None = None,
                 site_zone: str = "") -> None:
        self.clock = clock
        self.interval = interval
        self.site_zone = site_zone  # shows the site's clock (a demo site's site_time) when given
        self.stream = stream or sys.stderr
        self._last = float("-inf")
        self._shown = False

    def on_tick(self, snapshot: Snapshot) -> None:
        now = self.clock.now()
        if now - self._last < self.interval:
            return
        self._last = now
        width = shutil.get_terminal_size((160, 24)).columns
        clock_text = site_clock(snapshot, self.site_zone) if self.site_zone else ""
        self.stream.write("\r" + render(snapshot, clock_text)[: width - 1] + "\033[K")
        self.stream.flush()
        self._shown = True

    def clear(self) -> None:
        if self._shown:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self._shown = False

    def filter(self, record: logging.LogRecord) -> bool:
        self.clear()
        return True
