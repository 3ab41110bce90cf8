"""Supervision: a device that fails, vanishes, stalls or sends garbage is reported, retried with
backoff and picked up again, while readers never block."""

from __future__ import annotations

import time

from drivers import DeviceState, Supervision, open_device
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

    def buggy_open():  # type: ignore[no-untyped-def]
        calls.append(1)
        if len(calls) < 3:
            raise KeyError("bug")
        original()

    camera._open = buggy_open  # type: ignore[method-assign]
    with camera:
        assert camera.read(timeout=15.0) is not None
    assert len(calls) >= 3 and "unexpected KeyError" in camera.status().last_error
