"""The fixed-rate loop on the simulated clock: rates, latest-sample reads, overruns, failures."""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass

import pytest

from appliance.clock import SimClock
from appliance.estimator import Estimator, EstimatorContext, OutputSpec, Result, Status
from appliance.loop import EstimatorRunner, Loop
from appliance.outputs.base import Output
from appliance.workers import Worker
from drivers.samples import DeviceKind, Frame


class FakeCamera:
    """Stands in for a device: its latest frame is whatever the test set."""

    def __init__(self) -> None:
        self.sequence = 0
        self.reads = 0

    def sample_for(self, consumer: str) -> Frame:
        self.reads += 1
        self.sequence += 1
        import numpy as np

        return Frame(np.zeros((2, 2), np.uint8), timestamp=1000.0 + self.sequence,
                     sequence=self.sequence)

    def status(self):
        from drivers.base import DeviceState, DeviceStatus

        return DeviceStatus("cam", "fake://", DeviceKind.CAMERA, DeviceState.OK, self.sequence,
                            0, 0, "", 0.0)


@dataclass(frozen=True)
class Busy:
    seconds: float = 0.0
    fail_every: int = 0


class Probe(Estimator):
    """Records when it ran; can take (simulated) time or raise."""

    type_name = "probe"
    inputs = {"camera": DeviceKind.CAMERA}
    outputs = (OutputSpec("seen", "", "uint32", 0, 2**32 - 1, "sequence seen"),)
    Params = Busy

    def __init__(self, params: Busy, context: EstimatorContext) -> None:
        super().__init__(params, context)
        self.times: list[float] = []

    def _estimate(self, inputs: Mapping[str, object], now: float) -> Result:
        self.times.append(now)
        if self.params.fail_every and len(self.times) % self.params.fail_every == 0:
            raise ValueError("synthetic failure")
        self.context.clock.advance(self.params.seconds)  # type: ignore[attr-defined]  # a SimClock here
        return Result({"seen": inputs["camera"].sequence})


class Collect(Output):
    def __init__(self) -> None:
        super().__init__(None, None)  # type: ignore[arg-type]  # a bare test output: no config, no info
        self.snapshots = []

    def publish(self, snapshot) -> None:
        self.snapshots.append(snapshot)


def make_loop(rate=30.0, estimators=(("probe", 1, Busy()),), overrun="skip"):
    clock = SimClock()
    camera = FakeCamera()
    runners = []
    for name, divisor, params in estimators:
        context = EstimatorContext(name, None, clock, rate / divisor)
        runners.append(EstimatorRunner(name, Probe(params, context), divisor, {"camera": "cam"}))
    out = Collect()
    loop = Loop(clock, rate, runners, {"cam": camera}, [out], overrun=overrun)
    return loop, clock, camera, out


def test_each_estimator_runs_at_its_divisor_of_the_loop_rate():
    loop, clock, _, _out = make_loop(estimators=[("fast", 1, Busy()), ("slow", 3, Busy()),
                                                ("slower", 30, Busy())])
    loop.run(duration=60.0)  # one simulated minute in well under a second
    runs = {r.name: r.runs for r in loop.runners}
    assert loop.executed == 1800
    assert runs == {"fast": 1800, "slow": 600, "slower": 60}
    slow = loop.runners[1].estimator.times
    assert all(abs((b - a) - 0.1) < 1e-9 for a, b in itertools.pairwise(slow))
    assert loop.overruns == 0 and clock.now() == pytest.approx(60.0)


def test_ticks_run_on_absolute_deadlines():
    loop, _, _, _out = make_loop(rate=10.0)
    loop.run(duration=100.0)
    starts = loop.runners[0].estimator.times
    assert starts[-1] == pytest.approx(99.9)  # no accumulated drift after 1000 ticks
    assert all(abs(t - i * 0.1) < 1e-6 for i, t in enumerate(starts))


def test_estimator_reads_the_latest_sample_not_a_queue():
    loop, _, _camera, out = make_loop(estimators=[("probe", 10, Busy())])
    loop.run(duration=10.0)
    seen = [s.published["probe"].values["seen"] for s in out.snapshots if "probe" in s.published]
    assert len(seen) == 30 and seen == sorted(set(seen))  # one fresh sample per run


def test_overrun_skips_ticks_and_keeps_phase():
    period = 1 / 30
    loop, clock, _, _ = make_loop(estimators=[("probe", 1, Busy(seconds=2.5 * period))])
    loop.run(duration=10.0)
    starts = loop.runners[0].estimator.times
    # each tick ends 2.5 periods after it began: the next two deadlines have passed, so both
    # slots are skipped and the tick after runs on time: one run every third slot
    assert len(starts) == 100 and loop.overruns == 100
    assert loop.skipped == 2 * loop.overruns
    for t in starts:  # every tick still starts on the original grid
        assert abs(t / period - round(t / period)) < 1e-6
    assert clock.now() == pytest.approx(10.0, abs=4 * period)


def test_restart_policy_re_anchors_the_schedule():
    period = 1 / 30
    loop, _, _, _ = make_loop(estimators=[("probe", 1, Busy(seconds=1.5 * period))],
                              overrun="restart")
    loop.run(duration=1.0)
    starts = loop.runners[0].estimator.times
    assert loop.overruns > 0 and loop.skipped == 0
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert all(g == pytest.approx(1.5 * period) for g in gaps)


def test_failing_estimator_is_counted_and_the_loop_goes_on():
    loop, _, _, out = make_loop(estimators=[("flaky", 1, Busy(fail_every=4)), ("steady", 1, Busy())])
    loop.run(duration=2.0)
    flaky, steady = loop.runners
    assert flaky.errors == 15 and steady.errors == 0
    assert steady.runs == 60 and flaky.runs == 60
    assert "synthetic failure" in flaky.last_error
    statuses = [s.published["flaky"].status for s in out.snapshots]
    assert statuses.count(Status.ERROR) == 15 and statuses.count(Status.VALID) == 45
    errored = next(s for s in out.snapshots if s.published["flaky"].status == Status.ERROR)
    assert "seen" in errored.published["flaky"].values  # last good values kept, flagged
    system = loop.system_status()
    assert system.estimator_errors == 15
    stats = {e.name: e for e in system.estimators}
    assert stats["flaky"].errors == 15 and stats["steady"].runs == 60


def test_latency_and_jitter_are_reported():
    period = 1 / 30
    loop, _, _, _ = make_loop(estimators=[("probe", 1, Busy(seconds=0.2 * period))])
    loop.run(duration=5.0)
    system = loop.system_status()
    stats = system.estimators[0]
    assert stats.last_ms == pytest.approx(0.2 * period * 1e3)
    assert stats.mean_ms == pytest.approx(0.2 * period * 1e3)
    assert stats.p99_ms == pytest.approx(0.2 * period * 1e3)
    assert system.worst_tick_ms == pytest.approx(0.2 * period * 1e3)
    assert system.rate_hz == pytest.approx(30.0)


def test_disabled_estimator_does_not_run_and_reports_disabled():
    loop, _, _, out = make_loop()
    loop.set_enabled("probe", False)
    loop.run(duration=1.0)
    assert loop.runners[0].runs == 0
    assert out.snapshots[-1].latest["probe"].status == Status.DISABLED


def test_thread_worker_never_blocks_the_tick():
    import threading

    from tests.helpers import wait_for

    gate = threading.Event()
    loop, _, _camera, out = make_loop()
    runner = loop.runners[0]
    original = runner.estimator._estimate

    def blocked(inputs, now):
        gate.wait(30)
        return original(inputs, now)

    runner.estimator._estimate = blocked
    runner.worker = Worker(runner.estimator, "thread")
    try:
        for _ in range(6):  # the step is stuck in its worker; ticks go on
            loop.tick(loop.clock.now())
            loop.slot += 1
        assert loop.executed == 6 and runner.busy_skips == 5
        assert not any(s.published for s in out.snapshots)
        gate.set()
        assert wait_for(lambda: runner.pending is None or runner.pending.done())
        snapshot = loop.tick(loop.clock.now())
        result = snapshot.published["probe"]
        assert result.values["seen"] == 1  # the sample taken when the step started
        assert result.data_time == 1001.0
    finally:
        gate.set()
        loop.close()


def test_a_wall_clock_step_is_counted_and_the_schedule_stays_monotonic():
    from appliance.clock import SimClock
    from appliance.loop import Loop

    clock = SimClock()
    loop = Loop(clock, 10.0, [], {})
    loop.tick_hooks.append(lambda snap: clock.step_wall(-30.0) if snap.slot == 5 else None)
    loop.run(duration=2.0)
    assert loop.clock_steps == 1 and round(loop.last_clock_step_s) == -30
    assert loop.executed == 20 and loop.skipped == 0
    assert loop.system_status().counters["clock_steps"] == 1


class Flaky(Output):
    """Fails while ``broken`` is set."""

    def __init__(self) -> None:
        super().__init__(None, None)  # type: ignore[arg-type]  # a bare test output: no config, no info
        self.broken = True
        self.published = 0

    def publish(self, snapshot) -> None:
        if self.broken:
            raise OSError("disk gone")
        self.published += 1


def test_a_broken_output_is_counted_and_logged_sparingly(caplog):
    loop, _, _, out = make_loop()
    flaky = Flaky()
    loop.outputs.append(flaky)
    with caplog.at_level("INFO", logger="fieldsense.loop"):
        loop.run(max_ticks=250)
        flaky.broken = False
        loop.run(max_ticks=260)
    failures = [r for r in caplog.records if "output Flaky failed" in r.getMessage()]
    assert loop.output_errors == {"Flaky": 250}
    assert len(failures) == 5  # 1st, 2nd, 3rd, 100th, 200th
    assert any("publishes again" in r.getMessage() for r in caplog.records)
    assert flaky.published == 10
    assert len(out.snapshots) == 260  # the other output never missed a tick


class DriftingCamera(FakeCamera):
    """A camera at ``fps`` on the loop's clock, a little slower than its nominal rate."""

    def __init__(self, clock: SimClock, fps: float) -> None:
        super().__init__()
        self.clock, self.fps = clock, fps

    def sample_for(self, consumer: str) -> Frame:
        import numpy as np

        self.sequence = int(self.clock.now() * self.fps) + 1
        return Frame(np.zeros((2, 2), np.uint8), timestamp=1000.0 + self.sequence,
                     sequence=self.sequence)


def test_a_camera_at_the_estimators_rate_is_not_missed_when_its_phase_slips():
    clock = SimClock()
    camera = DriftingCamera(clock, fps=14.9)  # the estimator's slots every 1/15 s slip past it
    context = EstimatorContext("probe", None, clock, 15.0)
    runner = EstimatorRunner("probe", Probe(Busy(), context), 2, {"camera": "cam"})
    out = Collect()
    loop = Loop(clock, 30.0, [runner], {"cam": camera}, [out])
    loop.run(duration=60.0)
    times = [s.slot / 30.0 for s in out.snapshots if "probe" in s.published]
    seen = [s.published["probe"].values["seen"] for s in out.snapshots if "probe" in s.published]
    assert seen == sorted(set(seen)) and len(seen) >= int(60 * 14.9) - 1  # every frame once
    longest = max(b - a for a, b in itertools.pairwise(times))
    assert longest <= 1 / 15 + 1 / 30 + 1e-6  # at most one tick late, never a whole period


class LateFrameCamera(FakeCamera):
    """A camera at 15 frames/s whose frame 30 arrives 45 ms late (a busy moment)."""

    def __init__(self, clock: SimClock) -> None:
        super().__init__()
        self.clock = clock

    def sample_for(self, consumer: str) -> Frame:
        import numpy as np

        now = self.clock.now() + 1e-9
        self.sequence = int(now * 15) + 1 - (1 if 2.0 <= now < 2.045 else 0)
        return Frame(np.zeros((2, 2), np.uint8), timestamp=1000.0 + self.sequence,
                     sequence=self.sequence)


def test_a_late_frame_is_taken_at_the_next_tick_not_a_period_later():
    clock = SimClock()
    context = EstimatorContext("probe", None, clock, 15.0)
    runner = EstimatorRunner("probe", Probe(Busy(), context), 2, {"camera": "cam"})
    out = Collect()
    loop = Loop(clock, 30.0, [runner], {"cam": LateFrameCamera(clock)}, [out])
    loop.run(duration=4.0)
    ticks = [s.slot for s in out.snapshots if "probe" in s.published]
    assert max(b - a for a, b in itertools.pairwise(ticks)) <= 4  # two periods of 15 Hz
