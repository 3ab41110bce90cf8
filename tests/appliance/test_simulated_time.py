"""The whole appliance on the simulated clock: simulated devices keep in lockstep with the loop,
so minutes of appliance time run in seconds with every frame delivered on time."""

from __future__ import annotations

import itertools
import threading

import pytest

from appliance import config as config_module
from appliance.clock import SimClock
from appliance.daemon import Appliance
from appliance.estimator import Status
from appliance.outputs.base import Output

CONFIG = """
[loop]
rate_hz = 30
[devices.cam]
url = "sim://testcard?seed=5&fps=30&faults=disconnect@20:5"
retry_initial_s = 0.5
retry_max_s = 1.0
[estimators.scene_stats]
camera = "cam"
rate_hz = 10
"""


class Collect(Output):
    def __init__(self) -> None:
        super().__init__(None, None)  # type: ignore[arg-type]  # a bare test output: no config, no info
        self.results = []

    def publish(self, snapshot) -> None:
        if "scene_stats" in snapshot.published:
            self.results.append((snapshot.slot, snapshot.published["scene_stats"]))


def test_a_simulated_minute_with_a_disconnect_in_lockstep():
    clock = SimClock()
    out = Collect()
    config = config_module.loads(CONFIG)
    with Appliance(config, clock=clock, extra_outputs=[out]) as appliance:
        appliance.run(duration=60.0)
        device = appliance.devices["cam"].status()
    assert clock.now() >= 60.0
    valid = [(tick, r) for tick, r in out.results if r.status == Status.VALID]
    sequences = [r.values["frame_sequence"] for _, r in valid]
    assert sequences == sorted(sequences)
    before = [(t, r) for t, r in valid if t < 20 * 30]
    # before the fault: a fresh 30 fps frame for every 10 Hz run, three frames apart
    gaps = {b[1].values["frame_sequence"] - a[1].values["frame_sequence"]
            for a, b in itertools.pairwise(before[5:])}
    assert gaps == {3}
    stale = [t for t, r in out.results if r.status == Status.STALE]
    assert stale and all(20 * 30 <= t <= 27 * 30 for t in stale)  # only while unplugged
    assert valid[-1][0] > 50 * 30  # picked up again after the fault
    assert device.reconnects >= 1 and device.errors >= 1


CYCLE = """
[loop]
rate_hz = 10
[devices.cam]
url = "sim://testcard?seed=2&fps=10&cycle=4"
[estimators.scene_stats]
camera = "cam"
"""


class Frames(Output):
    def __init__(self, device) -> None:
        super().__init__(None, None)  # type: ignore[arg-type]  # a bare test output: no config, no info
        self.device, self.frames = device, []

    def publish(self, snapshot) -> None:
        frame = self.device.sample_for("test")
        if frame is not None and (not self.frames or frame.sequence != self.frames[-1].sequence):
            self.frames.append(frame)


def test_a_cycle_of_rendered_frames_is_re_served_read_only_with_advancing_sequence():
    clock = SimClock()
    with Appliance(config_module.loads(CYCLE), clock=clock) as appliance:
        out = Frames(appliance.devices["cam"])
        appliance.loop.outputs.append(out)
        appliance.run(duration=2.0)
    frames = out.frames
    sequences = [f.sequence for f in frames]  # the first tick may come before the first frame
    assert sequences == list(range(sequences[0], sequences[0] + len(frames))) and len(frames) >= 19
    by_slot = {}
    for f in frames:  # frame k shows cycle slot (k - 1) % 4, rendered once
        assert by_slot.setdefault((f.sequence - 1) % 4, f.image) is f.image
    assert not any(f.image.flags.writeable for f in frames)
    assert frames[1].timestamp - frames[0].timestamp == pytest.approx(0.1, abs=1e-6)


def test_a_device_reader_never_moves_simulated_time_before_the_loop_owns_the_clock():
    clock = SimClock()
    joined, stop = threading.Event(), threading.Event()

    def reader() -> None:
        clock.join()
        joined.set()
        try:
            clock.sleep_until(1.0, stop)
        finally:
            clock.leave()

    thread = threading.Thread(target=reader)
    thread.start()
    try:
        joined.wait(5.0)
        stop.wait(0.2)
        assert clock.now() == 0.0  # it waits for an owner instead of jumping time itself
        clock.sleep_until(1.0)  # this thread (not a participant) owns the clock while none is set
        thread.join(5.0)
        assert not thread.is_alive() and clock.now() == 1.0 and clock.lockstep_timeouts == 0
    finally:
        stop.set()
        thread.join()


TRACKER_SITE = """
[loop]
rate_hz = 30
[devices.arm]
url = "sim://tracker?seed=1"
[estimators.gesture]
tracker = "arm"
rate_hz = 30
"""


def test_the_simulated_tracker_streams_120_records_a_simulated_second():
    """The FASTRAK emulator runs on the SimClock in lockstep: however fast simulated time runs,
    the real driver reads 120 records a simulated second and the gesture estimator is fresh."""
    clock = SimClock()
    statuses: list[Status] = []

    def on_tick(snapshot) -> None:
        statuses.extend(r.status for r in snapshot.latest.values())

    appliance = Appliance(config_module.loads(TRACKER_SITE), clock=clock, tick_hooks=[on_tick])
    with appliance:
        appliance.run(duration=20.0)
        tracker = appliance.devices["arm"]
        records = list(tracker._records)
        emulator = tracker.emulator
        sent, discarded = emulator.records_sent, emulator.cycles_discarded
    assert clock.lockstep_timeouts == 0 and discarded == 0
    assert 0.98 * 2400 <= len(records) <= sent <= 2400 + 8  # 4 stations x 30 cycles x 20 s
    assert sent - len(records) <= 4  # all but the cycle written as the run ended are in
    span = records[-1].timestamp - records[0].timestamp
    assert 19.5 <= span <= 20.0  # stamped on the simulated wall clock
    assert statuses.count(Status.STALE) <= 0.02 * len(statuses)
    assert statuses.count(Status.VALID) >= 0.95 * len(statuses)
