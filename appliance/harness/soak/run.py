"""Soak: the appliance on the simulated clock for hours of appliance time, watched for growth.

Every ``sample_minutes`` of simulated time it records the process's resident memory and the
real time the loop spent (per tick and per simulated second); at the end it reports memory
growth against a bound, tick-time drift (last window against the first settled one), error
counts (estimators, devices, overruns, lockstep timeouts, warnings and errors logged), register
consistency (``appliance.harness.soak.check``), what ran at what rate, and the speed-up over real time.
Estimator costs are real milliseconds (on the simulated clock the loop's own figures are
simulated time, which does not pass during a step).
"""

from __future__ import annotations

import logging
import resource
import statistics
import tempfile
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from appliance import config as config_module
from appliance.clock import SimClock
from appliance.config import Config
from appliance.daemon import Appliance
from appliance.harness.memory import rss_mb
from appliance.harness.soak.check import RegisterCheck
from appliance.snapshot import Snapshot
from drivers.frames import parse_time

WORKDIR = "{workdir}"  # placeholder in soak.toml: a temporary folder the soak fills in


def soak_site(workdir: Path) -> Config:
    """The built-in soak site (``appliance/harness/soak/soak.toml``) with its outdoor scene file written
    into ``workdir`` (the illumination estimator needs the scene the simulated camera shows)."""
    from simulator.outdoor import OutdoorScene, write_scene
    from simulator.scenario import load_scenario

    write_scene(OutdoorScene(load_scenario("outdoor"), 1), workdir / "outdoor-scene")
    text = resources.files("appliance.harness.soak").joinpath("soak.toml").read_text("utf-8")
    return config_module.loads(text.replace(WORKDIR, str(workdir)), source="built-in soak.toml")


@dataclass
class Window:
    sim_hours: float
    rss_mb: float
    tick_ms_median: float
    tick_ms_p99: float
    tick_ms_mean: float
    real_s_per_sim_s: float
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
    _window_sim: float = 0.0
    progress: Callable[[Window], None] | None = None  # called with each new window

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
            if self.progress is not None:
                self.progress(self.windows[-1])

    def _window(self, now: float, snapshot: Snapshot) -> Window:
        costs = sorted(self._costs)
        system = snapshot.system
        spent = sum(costs)
        pace = spent / (now - self._window_sim) if now > self._window_sim else 0.0
        self._window_sim = now
        return Window(
            sim_hours=now / 3600, rss_mb=rss_mb() or 0.0,
            tick_ms_median=statistics.median(costs) * 1e3,
            tick_ms_p99=costs[min(len(costs) - 1, int(0.99 * len(costs)))] * 1e3,
            tick_ms_mean=spent / len(costs) * 1e3, real_s_per_sim_s=pace,
            ticks=system.ticks_run, estimator_errors=system.estimator_errors,
            device_errors=sum(d.errors for d in system.devices), overruns=system.overruns,
        )


@dataclass
class StepCost:
    """Real seconds an estimator's steps took: count, total, worst and the recent ones (a
    bounded window, so the soak's own bookkeeping does not grow)."""

    runs: int = 0
    total: float = 0.0
    worst: float = 0.0
    recent: deque[float] = field(default_factory=lambda: deque(maxlen=10_000))

    def wrap(self, step: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            began = time.perf_counter()
            try:
                return step(*args, **kwargs)
            finally:
                spent = time.perf_counter() - began
                self.runs += 1
                self.total += spent
                self.worst = max(self.worst, spent)
                self.recent.append(spent)
        return timed

    def figures(self) -> dict[str, float]:
        recent = np.array(self.recent or [0.0]) * 1e3
        return {"real_ms_mean": self.total / self.runs * 1e3 if self.runs else 0.0,
                "real_ms_p99_recent": float(np.percentile(recent, 99)),
                "real_ms_max": self.worst * 1e3, "real_s_total": self.total}


class LogCount(logging.Handler):
    """Counts warnings and errors logged by the appliance, by logger name and level."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.counts: Counter[str] = Counter()

    def emit(self, record: logging.LogRecord) -> None:
        self.counts[f"{record.levelname} {record.name}"] += 1


def soak(config: Config, hours: float, sample_minutes: float = 10.0, check_s: float = 30.0,
         live_reads: bool = True, progress: Callable[[Window], None] | None = None,
         start: str | None = None) -> dict[str, Any]:
    """Run ``config`` for ``hours`` of simulated time; returns the figures (see the module).
    ``progress`` is called with each sample window as it is taken; ``start`` (ISO-8601 with an
    offset) is the simulated wall time the soak begins at (default: SimClock's)."""
    clock = SimClock() if start is None else SimClock(epoch=parse_time(start))
    watch = SoakWatch(clock, sample_minutes * 60.0, progress=progress)
    logs = LogCount()
    logging.getLogger("fieldsense").addHandler(logs)
    began = time.perf_counter()
    try:
        appliance = Appliance(config, clock=clock, tick_hooks=[watch.on_tick])
        checker = RegisterCheck(appliance, check_s, live=live_reads)
        appliance.loop.tick_hooks.append(checker.on_tick)
        steps = {r.name: StepCost() for r in appliance.loop.runners}
        for runner in appliance.loop.runners:
            runner.estimator.step = steps[runner.name].wrap(runner.estimator.step)  # type: ignore[method-assign]  # timed on this instance
        try:
            appliance.start()
            started = time.perf_counter()
            appliance.run(duration=hours * 3600.0)
            ran = time.perf_counter() - started
            system = appliance.loop.system_status()
            inventory = _inventory(appliance, system, steps, hours * 3600.0)
        finally:
            checker.close()
            appliance.close()
    finally:
        logging.getLogger("fieldsense").removeHandler(logs)
    total = time.perf_counter() - began
    figures = {
        "sim_hours": hours, "real_s": total, "startup_s": started - began, "run_s": ran,
        "speedup": hours * 3600.0 / ran, "speedup_with_startup": hours * 3600.0 / total,
        "sim_start": datetime.fromtimestamp(clock.wall() - clock.now(), UTC).isoformat(),
        "ticks": system.ticks_run, "ticks_scheduled": round(hours * 3600.0 * config.loop.rate_hz),
        "loop_rate_hz": config.loop.rate_hz, "sim_s_end": clock.now(),
        **_memory(watch.windows), **_drift(watch.windows),
        "estimator_errors": system.estimator_errors,
        "device_errors": sum(d.errors for d in system.devices),
        "device_reconnects": sum(d.reconnects for d in system.devices),
        "overruns": system.overruns, "skipped_ticks": system.skipped_ticks,
        "lockstep_timeouts": clock.lockstep_timeouts, "lockstep_handoffs": clock.handoffs,
        "log_warnings_errors": dict(logs.counts),
        "registers": {"checked": checker.enabled, "check_every_sim_s": check_s,
                      "history_entries": checker.history.size(),
                      **asdict(checker.figures)},
        **inventory,
        "windows": [vars(w) for w in watch.windows],
    }
    return figures


def _memory(windows: list[Window]) -> dict[str, float]:
    """Growth from the first settled window (after start-up allocations) to the last, and the
    fitted trend over the settled windows."""
    settled = windows[1:] if len(windows) > 2 else windows
    first, last = settled[0], settled[-1]
    slope = 0.0
    if len(settled) > 2 and settled[-1].sim_hours > settled[0].sim_hours:
        slope = float(np.polyfit([w.sim_hours for w in settled], [w.rss_mb for w in settled], 1)[0])
    return {"rss_start_mb": first.rss_mb, "rss_end_mb": last.rss_mb,
            "rss_growth_mb": last.rss_mb - first.rss_mb, "rss_max_mb": max(w.rss_mb for w in settled),
            "rss_trend_mb_per_h": slope,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _drift(windows: list[Window]) -> dict[str, float]:
    """Real time per tick, last window against the first settled one (median and mean)."""
    settled = windows[1:] if len(windows) > 2 else windows
    first, last = settled[0], settled[-1]

    def pct(a: float, b: float) -> float:
        return 100.0 * (b / a - 1.0) if a > 0 else 0.0

    return {"tick_ms_first": first.tick_ms_median, "tick_ms_last": last.tick_ms_median,
            "tick_drift_pct": pct(first.tick_ms_median, last.tick_ms_median),
            "tick_ms_mean_first": first.tick_ms_mean, "tick_ms_mean_last": last.tick_ms_mean,
            "tick_mean_drift_pct": pct(first.tick_ms_mean, last.tick_ms_mean)}


def _inventory(appliance: Appliance, system: Any, steps: dict[str, StepCost],
               sim_s: float) -> dict[str, Any]:
    """What ran at what rate: devices, estimators (declared and achieved), outputs."""
    devices = {}
    for status in system.devices:
        devices[status.name] = {"url": status.url, "kind": status.kind.value, "samples": status.samples,
                                "rate_hz": status.samples / sim_s, "errors": status.errors,
                                "reconnects": status.reconnects, "state": status.state.name}
    estimators = {}
    for runner, stats in zip(appliance.loop.runners, system.estimators, strict=True):
        estimators[runner.name] = {
            "type": runner.estimator.type_name, "enabled": runner.enabled,
            "declared_rate_hz": appliance.loop.rate_hz / runner.divisor,
            "runs": runner.runs, "achieved_rate_hz": runner.runs / sim_s,
            "worker": runner.worker.kind, "busy_skips": runner.busy_skips,
            "errors": runner.errors, "status": stats.status.name,
            **steps[runner.name].figures(),
        }
    outputs = [type(o).__name__ for o in appliance.outputs]
    return {"devices": devices, "estimators": estimators, "outputs": outputs,
            "jsonl_lines": _jsonl_lines(appliance)}


def _jsonl_lines(appliance: Appliance) -> int | None:
    spec = appliance.config.outputs.get("jsonl")
    path = getattr(spec, "path", "-") if spec is not None else "-"
    if path == "-" or not Path(path).is_file():
        return None
    with open(path, "rb") as handle:
        return sum(1 for _ in handle)


def soak_figures(config_path: str | None, hours: float, **options: Any) -> dict[str, Any]:
    """Soak ``config_path`` (a TOML file), or the built-in soak site when None."""
    if config_path is not None:
        return soak(config_module.load(config_path), hours, **options)
    with tempfile.TemporaryDirectory(prefix="fieldsense-soak-") as workdir:
        return soak(soak_site(Path(workdir)), hours, **options)
