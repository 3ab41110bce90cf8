"""Supervision: a device that fails, vanishes, stalls or sends garbage is reported, retried with
backoff and picked up again, while readers never block."""

from __future__ import annotations

import threading
import time

from drivers import DeviceState, Supervision, open_device
from drivers.base import HEALTHY_STATES, START_GRACE_S, Device
from drivers.samples import DeviceKind
from drivers.url import DeviceUrl
from tests.helpers import wait_for

FAST = Supervision(stall_timeout_s=0.3, reconnect_after_s=0.0, retry_initial_s=0.05, retry_max_s=0.2)


def test_disconnected_camera_is_picked_up_again():
    camera = open_device("sim://testcard?fps=50", supervision=FAST)
    with camera:
        first = camera.read(timeout=10.0)
        assert first is not None and camera.status().state == DeviceState.OK
        camera.inject("disconnect", 0.5)
        assert wait_for(lambda: camera.status().state in (DeviceState.RECONNECTING,
                                                         DeviceState.FAILED))
        assert "cable pulled" in camera.status().last_error or "unplugged" in camera.status().last_error
        assert wait_for(lambda: camera.status().state == DeviceState.OK and
                        camera.status().reconnects >= 1)
        later = camera.read(timeout=10.0, after=first.sequence)
        assert later is not None and later.sequence > first.sequence


def test_device_absent_at_start_is_retried_until_it_appears():
    camera = open_device("sim://testcard?fps=50&faults=disconnect@0:0.6", supervision=FAST)
    with camera:
        assert wait_for(lambda: camera.status().state == DeviceState.FAILED)
        assert camera.sample_for("loop") is None  # the loop is never blocked by it
        assert camera.read(timeout=15.0) is not None
        assert camera.status().errors >= 1


def test_garbage_is_rejected_and_reading_recovers():
    camera = open_device("sim://testcard?fps=50", supervision=FAST)
    with camera:
        good = camera.read(timeout=10.0)
        camera.inject("garbage", 0.3)
        assert wait_for(lambda: "bad image" in camera.status().last_error)
        assert wait_for(lambda: camera.status().state == DeviceState.OK)
        after = camera.read(timeout=10.0, after=good.sequence + 20)
        assert after is not None and after.image.shape == (480, 640, 3)


def test_stall_is_reported_then_clears():
    camera = open_device("sim://testcard?fps=50", supervision=FAST)
    with camera:
        camera.read(timeout=10.0)
        camera.inject("stall", 1.0)
        assert wait_for(lambda: camera.status().state == DeviceState.STALLED)
        assert wait_for(lambda: camera.status().state == DeviceState.OK)


def test_stalled_device_is_reopened_after_reconnect_after_s():
    supervision = Supervision(stall_timeout_s=0.1, reconnect_after_s=0.3, retry_initial_s=0.05)
    camera = open_device("sim://testcard?fps=50", supervision=supervision)
    with camera:
        camera.read(timeout=10.0)
        camera.inject("stall", 1.5)
        assert wait_for(lambda: "reopening" in camera.status().last_error)
        assert wait_for(lambda: camera.status().reconnects >= 1)


def test_close_is_idempotent_and_prompt():
    camera = open_device("sim://testcard?fps=5").start()
    camera.read(timeout=10.0)
    began = time.monotonic()
    camera.close()
    camera.close()
    assert camera.status().state == DeviceState.CLOSED
    assert time.monotonic() - began < 10.0


def test_a_backend_bug_in_open_is_reported_and_retried():
    camera = open_device("sim://testcard?fps=50", supervision=FAST)
    calls = []
    original = camera._open

    def buggy_open():
        calls.append(1)
        if len(calls) < 3:
            raise KeyError("bug")
        original()

    camera._open = buggy_open
    with camera:
        assert camera.read(timeout=15.0) is not None
    assert len(calls) >= 3 and "unexpected KeyError" in camera.status().last_error


class _ManualClock:
    """Time that moves only when the test says so."""

    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t

    def wall(self) -> float:
        return 1.7e9 + self.t

    def sleep_until(self, deadline, stop=None) -> None:
        time.sleep(0.01)


class _SlowToOpen(Device):
    """A camera whose first open hangs until the test lets it go."""

    kind = DeviceKind.CAMERA

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.release = threading.Event()

    def _open(self) -> None:
        self.release.wait(10.0)

    def _read(self):
        time.sleep(0.01)
        return None


def test_a_first_open_is_starting_not_a_fault_until_it_hangs_past_its_grace():
    clock = _ManualClock()
    camera = _SlowToOpen(DeviceUrl.parse("sim://slow"), clock=clock,
                         supervision=Supervision(reconnect_after_s=0.0))
    with camera:
        assert camera.status().state == DeviceState.STARTING
        assert DeviceState.STARTING in HEALTHY_STATES  # start-up latches no fault
        clock.t += START_GRACE_S + 1
        assert camera.status().state == DeviceState.STALLED  # hung while opening
        assert camera.status().state not in HEALTHY_STATES
        camera.release.set()
        assert wait_for(lambda: camera.status().state == DeviceState.OK)
