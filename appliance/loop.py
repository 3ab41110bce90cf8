"""The fixed-rate estimation loop.

Ticks run on absolute deadlines (``due += period``) of an injectable clock. Each estimator runs
every ``divisor`` ticks on the latest sample of each device it reads. A tick that overruns its
deadline makes the loop skip the ticks it missed (counted) instead of drifting; an estimator
that raises is logged, counted and reported, and the loop goes on. Where a step runs (in the
tick, a thread, a child process) is its runner's ``Worker`` (``appliance/workers.py``).
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from appliance.clock import Clock, SimClock
from appliance.estimator import Estimator, EstimatorRecipe, Result, Status
from appliance.outputs.base import Output
from appliance.snapshot import ApplianceState, EstimatorStats, Snapshot, SystemStatus
from appliance.workers import RemoteEstimator, Worker
from drivers.base import HEALTHY_STATES, Device
from drivers.samples import Sample

if TYPE_CHECKING:
    from appliance.outputs.state import PublishedState

log = logging.getLogger("fieldsense.loop")
WINDOW = 1000  # samples kept for percentiles
CLOCK_STEP_S = 1.0  # wall minus monotonic moving by more than this between ticks: a clock step


def percentile(values: Iterable[float], q: float) -> float:
    data = np.fromiter(values, dtype=float)
    return float(np.percentile(data, q)) if data.size else 0.0


@dataclass
class EstimatorRunner:
    """One estimator instance in the loop, with its wiring, its worker (built from
    ``worker_kind``: "inline", "thread" or "process") and latency figures (seconds).
    ``estimator``: built, or a recipe the worker builds (a process worker only in its child);
    after construction the worker's estimator (for ``process`` its ``RemoteEstimator``)."""

    name: str
    estimator: Estimator | EstimatorRecipe | RemoteEstimator
    divisor: int
    wiring: Mapping[str, str]
    enabled: bool = True
    worker_kind: str = "inline"
    # role -> the runner whose latest Result it reads (config: [estimators.X] role = "other")
    result_sources: Mapping[str, str] = field(default_factory=dict)
    rate_rule: str = ""  # why it runs below its declared rate (config rate_hz_at_cores), or ""
    runs: int = 0
    errors: int = 0
    last_error: str = ""
    next_slot: int = 0
    latencies: deque[float] = field(default_factory=lambda: deque(maxlen=WINDOW))
    total_time: float = 0.0
    last_result: Result | None = None
    worker: Worker = field(init=False, repr=False)
    pending: Future[Result | None] | None = None  # the step under way in the worker's thread
    busy_skips: int = 0  # due while its worker was still busy with the previous data
    waited: int = 0  # ticks it has waited past its slot for a new sample
    _p99: float = 0.0
    _p99_runs: int = -1

    def __post_init__(self) -> None:
        self.worker = Worker(self.estimator, self.worker_kind)  # type: ignore[arg-type]
        self.estimator = self.worker.estimator

    def stats(self) -> EstimatorStats:
        """Figures in ms; the p99 is refreshed every 16 runs (it costs a sort)."""
        if self.runs - self._p99_runs >= 16 or self._p99_runs < 0:
            self._p99 = percentile(self.latencies, 99)
            self._p99_runs = self.runs
        last = self.latencies[-1] if self.latencies else 0.0
        mean = self.total_time / self.runs if self.runs else 0.0
        status = self.last_result.status if self.last_result else Status.NO_DATA
        if not self.enabled:
            status = Status.DISABLED
        return EstimatorStats(self.name, self.enabled, self.runs, self.errors, last * 1e3,
                              mean * 1e3, self._p99 * 1e3, status,
                              self.last_error, self.rate_rule)


class Loop:
    """Runs estimators at a fixed rate and hands each tick's snapshot to the outputs."""

    def __init__(
        self,
        clock: Clock,
        rate_hz: float,
        runners: list[EstimatorRunner],
        devices: Mapping[str, Device],
        outputs: list[Output] | None = None,
        overrun: str = "skip",
        tick_hooks: list[Callable[[Snapshot], None]] | None = None,
        published: PublishedState | None = None,
    ) -> None:
        """``published``: the state the outputs read, published before them each tick."""
        self.clock = clock
        self.period = 1.0 / rate_hz
        self.rate_hz = rate_hz
        self.runners = runners
        self.devices = devices
        self.outputs = outputs or []
        self.published = published
        self.overrun = overrun
        self.tick_hooks = tick_hooks or []
        self.stop_event = threading.Event()
        self.slot = 0
        self.executed = 0
        self.overruns = 0
        self.skipped = 0
        self.tick_times: deque[float] = deque(maxlen=WINDOW)
        self.jitters: deque[float] = deque(maxlen=WINDOW)
        self.tick_starts: deque[float] = deque(maxlen=64)
        self.started_at = clock.now()
        self._percentiles = (0.0, 0.0, 0.0)
        self._percentiles_at = float("-inf")
        self._latest: dict[str, Result] = {}
        self.state = ApplianceState.STARTING
        self.clock_step_s = CLOCK_STEP_S
        self.clock_steps = 0
        self.last_clock_step_s = 0.0
        self._wall_offset: float | None = None
        self.output_errors: dict[str, int] = {}  # output class name -> failed publishes
        # called with (runner, inputs, t0, result) for every result a step gives (in the thread
        # that ran it); must be quick and never block (a recorder's queue)
        self.step_observers: list[Callable[..., None]] = []
        self._failing_outputs: set[str] = set()

    def stop(self) -> None:
        self.stop_event.set()

    def run(self, duration: float | None = None, max_ticks: int | None = None) -> None:
        """Tick until stopped, for ``duration`` seconds of clock time, or ``max_ticks`` ticks."""
        if isinstance(self.clock, SimClock):
            self.clock.owner = threading.get_ident()
        self.started_at = start = self.clock.now()
        first_slot = self.slot
        last_slot = math.inf if duration is None else first_slot + duration / self.period - 1e-6
        self.state = ApplianceState.RUNNING
        while not self.stop_event.is_set():
            if max_ticks is not None and self.executed >= max_ticks:
                break
            due = start + (self.slot - first_slot) * self.period  # absolute, never accumulated
            self.tick(due)
            self.slot += 1
            due = start + (self.slot - first_slot) * self.period
            now = self.clock.now()
            if now > due:
                if self.overrun == "restart":
                    self.overruns += 1
                    start, first_slot, due = now, self.slot, now
                else:
                    self._skip(now, due)
                    due = start + (self.slot - first_slot) * self.period
            if self.slot >= last_slot:
                self.clock.sleep_until(self.started_at + duration, self.stop_event)  # type: ignore[operator]  # a finite last_slot means a duration
                break
            self.clock.sleep_until(due, self.stop_event)
        self.state = ApplianceState.STOPPING

    def tick(self, due: float) -> Snapshot:
        """Run one tick scheduled at ``due``; returns what was published."""
        began = self.clock.now()
        self._check_wall_step(began)
        self.jitters.append(max(0.0, began - due))
        self.tick_starts.append(began)
        published: dict[str, Result] = {}
        for runner in self.runners:
            result = self._service(runner)
            if result is not None:
                published[runner.name] = result
                self._latest[runner.name] = result
        self.executed += 1
        snapshot = Snapshot(self.slot, self.clock.wall(), self.system_status(), published,
                            dict(self._latest))
        for output in ([self.published] if self.published else []) + self.outputs:
            self._publish(output, snapshot)
        for hook in self.tick_hooks:
            try:
                hook(snapshot)
            except Exception as exc:
                log.error("tick hook failed: %s", exc)
        self.tick_times.append(self.clock.now() - began)
        return snapshot

    def _publish(self, output: Output | PublishedState, snapshot: Snapshot) -> None:
        """Hand ``snapshot`` to ``output``; a failing output is counted and logged at its 1st,
        2nd, 3rd and every 100th failure, and once when it publishes again."""
        name = type(output).__name__
        try:
            output.publish(snapshot)
        except Exception as exc:  # an output bug must not stop the loop
            count = self.output_errors[name] = self.output_errors.get(name, 0) + 1
            self._failing_outputs.add(name)
            if count <= 3 or count % 100 == 0:
                log.error("output %s failed (%d so far): %s", name, count, exc)
            return
        if name in self._failing_outputs:
            self._failing_outputs.discard(name)
            log.info("output %s publishes again (%d failures so far)", name, self.output_errors[name])

    def set_enabled(self, name: str, enabled: bool) -> None:
        for runner in self.runners:
            if runner.name == name:
                runner.enabled = enabled
                if not enabled:
                    self._latest[name] = Result({}, Status.DISABLED, 0.0, None, "disabled")
                return
        raise KeyError(name)

    def close(self) -> None:
        """Stop estimator workers (waiting for a step under way); safe to call twice."""
        for runner in self.runners:
            runner.worker.close()

    def _service(self, runner: EstimatorRunner) -> Result | None:
        """Collect a finished worker result, run commands queued during it, and start the
        estimator when it is due."""
        result = None
        if runner.pending is not None and runner.pending.done():
            result = runner.pending.result()
            runner.pending = None
        if runner.pending is None:
            runner.worker.flush()
        if self.slot < runner.next_slot or not runner.enabled:
            return result
        inputs: dict[str, Sample | Result | None] = {
            role: self.devices[dev].sample_for(runner.name) for role, dev in runner.wiring.items()}
        if self._wait_for_news(runner, inputs):  # (it sets the next slot)
            return result
        inputs.update({role: self._latest.get(other) for role, other in runner.result_sources.items()})
        if runner.worker.kind == "inline":
            return self._execute(runner, inputs, self.clock.now())
        if runner.pending is None:
            runner.pending = runner.worker.submit(self._execute, runner, inputs, self.clock.now())
        else:
            runner.busy_skips += 1
        return result

    def _wait_for_news(self, runner: EstimatorRunner,
                       inputs: Mapping[str, Sample | Result | None]) -> bool:
        """True when a due estimator that needs fresh input would see the same samples as last
        time: it then looks again at the next tick instead of a period later, so a camera at
        the estimator's own rate that slips in phase, or a frame that comes a little late, is
        taken within a tick and no result is older than two periods. While nothing new comes,
        the step still runs once a period (it reports STALE inputs as before) and the estimator
        keeps looking every tick."""
        unchanged = runner.worker.estimator.unchanged(inputs)
        if unchanged and runner.waited < runner.divisor - 1:
            runner.waited += 1
            runner.next_slot = self.slot + 1
            return True
        runner.waited = 0
        runner.next_slot = self.slot + (1 if unchanged else runner.divisor)
        return False

    def _execute(self, runner: EstimatorRunner, inputs: Mapping[str, Sample | Result | None],
                 t0: float) -> Result | None:
        """One step with its error handling and latency figures (inline or in the worker)."""
        try:
            result = runner.worker.step(inputs, t0)
        except Exception as exc:
            runner.errors += 1
            runner.last_error = f"{type(exc).__name__}: {exc}"
            if runner.errors <= 3 or runner.errors % 100 == 0:
                log.error("estimator %s failed (%d so far): %s", runner.name, runner.errors,
                          runner.last_error)
            previous = runner.last_result
            result = (previous.with_status(Status.ERROR, runner.last_error) if previous
                      else Result({}, Status.ERROR, 0.0, None, runner.last_error))
        elapsed = self.clock.now() - t0
        runner.runs += 1
        runner.total_time += elapsed
        runner.latencies.append(elapsed)
        if result is not None:
            runner.last_result = result
            for observe in self.step_observers:
                try:
                    observe(runner, inputs, t0, result)
                except Exception as exc:  # an observer must never stop the step
                    log.error("step observer failed: %s", exc)
        return result

    def _check_wall_step(self, now: float) -> None:
        """Count and log a step of the wall clock against the monotonic one (an NTP step); the
        schedule runs on the monotonic clock, so only timestamps move with it."""
        offset = self.clock.wall() - now
        previous, self._wall_offset = self._wall_offset, offset
        if previous is None or abs(offset - previous) <= self.clock_step_s:
            return
        self.clock_steps += 1
        self.last_clock_step_s = offset - previous
        log.warning("clock: the wall clock stepped by %+.3f s at tick %d (step %d); the loop keeps "
                    "its schedule on the monotonic clock, timestamps follow the new wall time",
                    self.last_clock_step_s, self.executed, self.clock_steps)

    def counters(self) -> dict[str, int]:
        """Fault counters: the loop's clock steps, plus the ``counters()`` of every output and
        device that has them (summed by name)."""
        totals = {"clock_steps": self.clock_steps}
        for source in (*self.outputs, *self.devices.values()):
            method = getattr(source, "counters", None)
            if method is None:
                continue
            try:
                values = method()
            except Exception as exc:  # a counter must never stop the tick
                log.error("counters of %s failed: %s", type(source).__name__, exc)
                continue
            for name, value in values.items():
                totals[name] = totals.get(name, 0) + int(value)
        return totals

    def _skip(self, now: float, due: float) -> None:
        """Late for the next deadline: skip every slot whose deadline has passed."""
        self.overruns += 1
        missed = math.ceil((now - due) / self.period - 1e-9)
        self.skipped += missed
        self.slot += missed

    def system_status(self) -> SystemStatus:
        now = self.clock.now()
        if now - self._percentiles_at >= 0.5:
            self._percentiles = (max(self.tick_times, default=0.0),
                                 percentile(self.tick_times, 99), percentile(self.jitters, 99))
            self._percentiles_at = now
        worst, p99, jitter = self._percentiles
        starts = self.tick_starts
        rate = (len(starts) - 1) / (starts[-1] - starts[0]) if len(starts) > 1 and \
            starts[-1] > starts[0] else 0.0
        devices = tuple(d.status() for d in self.devices.values())
        estimators = tuple(r.stats() for r in self.runners)
        degraded = any(d.state not in HEALTHY_STATES for d in devices) or any(
            e.status == Status.ERROR for e in estimators)
        state = ApplianceState.DEGRADED if degraded and self.state == ApplianceState.RUNNING \
            else self.state
        return SystemStatus(
            state=state, ticks_run=self.executed, uptime_s=now - self.started_at, rate_hz=rate,
            target_rate_hz=self.rate_hz, worst_tick_ms=worst * 1e3, p99_tick_ms=p99 * 1e3,
            jitter_p99_ms=jitter * 1e3, overruns=self.overruns, skipped_ticks=self.skipped,
            estimator_errors=sum(r.errors for r in self.runners), devices=devices,
            estimators=estimators, counters=self.counters(),
        )
