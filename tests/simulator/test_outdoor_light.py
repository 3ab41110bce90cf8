"""Shadow steps of sim://outdoor and the caster that casts the next step's planes ahead."""

import threading

import numpy as np
import pytest

from drivers.frames import parse_time
from simulator.outdoor import OutdoorScene
from simulator.outdoor_light import SHADOW_REUSE_RAD, SHADOW_STEP_S, PlaneCaster, shadow_step
from simulator.scenario import load_scenario


def _scene(start: str, **params) -> OutdoorScene:
    return OutdoorScene(load_scenario("outdoor"), 2, start=start, scale=0.25, ball_period_s=60.0, **params)


def test_a_frame_cast_ahead_equals_the_synchronous_frame():
    """Frames across three shadow steps: the planes cast in the caster's thread (a started
    scene, as a live device's) give the very frames the planes cast on the rendering thread give."""
    ahead = _scene("2026-06-21T10:00:00Z")
    inline = _scene("2026-06-21T10:00:00Z")
    ahead.start()
    try:
        for index, t in enumerate(np.arange(0.0, 12.01, 0.5)):
            np.testing.assert_array_equal(ahead.render(float(t), index), inline.render(float(t), index))
    finally:
        ahead.close()
    assert ahead.caster.cast_inline == 1  # the first frame's step; the next two came from the thread
    assert ahead.caster.ahead_taken == 2 and ahead.caster.cast_ahead == 3  # one more under way at the end
    assert inline.caster.cast_inline == 3 and inline.caster.cast_ahead == 0


def test_shadow_steps_keep_the_sun_within_the_reuse_angle():
    """At the edges of a shadow step (the farthest a frame is from its step's time), from
    sunrise to noon at an equinox (the sun turns fastest then) and at a solstice."""
    scene = _scene("2026-03-20T00:00:00Z")
    for day in ("2026-03-20T05:00:00Z", "2026-06-21T02:30:00Z"):
        for hour in range(0, 7):
            step = shadow_step(parse_time(day) + hour * 3600.0)
            sun = scene.sun_position(step * SHADOW_STEP_S)[2]
            for edge in (-0.4999, 0.4999):
                epoch = (step + edge) * SHADOW_STEP_S
                assert shadow_step(epoch) == step
                assert np.linalg.norm(scene.sun_position(epoch)[2] - sun) <= SHADOW_REUSE_RAD


def test_a_scene_not_started_casts_on_the_rendering_thread_only():
    casts = _Casts()
    caster = PlaneCaster(casts, _sun_at)
    for epoch in (100.0, 103.0, 108.0):
        caster.planes(epoch, True)
    assert [sun for sun, _, _ in casts.calls] == [100.0, 105.0, 110.0]
    assert {name for _, _, name in casts.calls} == {threading.current_thread().name}
    caster.start()
    caster.close()
    caster.planes(113.0, True)  # closed: on this thread again
    assert casts.calls[-1][2] == threading.current_thread().name and caster.cast_ahead == 0


def test_night_frames_share_one_cast():
    scene = _scene("2026-12-17T22:00:00Z")
    for index, t in enumerate((0.0, 30.0, 600.0)):
        scene.render(t, index)
    assert scene.shadow_sun(0.0) is None
    assert scene.caster.cast_inline == 1 and scene.caster.cast_ahead == 0


class _Casts:
    """A cast function that records the suns it was asked for (thread by thread)."""

    def __init__(self, fail_after: int | None = None) -> None:
        self.calls: list[tuple[float, bool, str]] = []
        self.fail_after = fail_after

    def __call__(self, sun: np.ndarray, up: bool) -> tuple[float, bool]:
        self.calls.append((float(sun[0]), up, threading.current_thread().name))
        if self.fail_after is not None and len(self.calls) > self.fail_after:
            raise RuntimeError("ray cast failed")
        return float(sun[0]), up


def _sun_at(epoch: float) -> np.ndarray:
    return np.array([epoch, 0.0, 1.0])  # a stand-in ephemeris: the step's epoch in x


def test_the_caster_casts_ahead_only_for_frames_in_sequence():
    casts = _Casts()
    caster = PlaneCaster(casts, _sun_at)
    caster.start()
    try:
        assert caster.planes(100.0, True) == (100.0, True)  # step 20, on this thread
        assert caster.planes(101.0, True) == (100.0, True)  # the same step: no cast
        assert caster.planes(103.0, True) == (105.0, True)  # step 21 from the thread
        assert caster.planes(500.0, True) == (500.0, True)  # a jump: cast here, nothing ahead
        caster.planes(0.0, False)
    finally:
        caster.close()
    threads = [name for _, _, name in casts.calls]
    assert [sun for sun, _, _ in casts.calls] == [100.0, 105.0, 110.0, 500.0, 0.0]
    assert threads[1] == threads[2] == "outdoor-cast-ahead_0"
    assert threads[0] == threads[3] == threads[4] == threading.current_thread().name
    assert (caster.cast_inline, caster.cast_ahead, caster.ahead_taken) == (3, 2, 1)


def test_a_failed_cast_ahead_is_raised_by_the_frame_that_needs_it():
    caster = PlaneCaster(_Casts(fail_after=1), _sun_at)
    caster.start()
    try:
        caster.planes(100.0, True)
        with pytest.raises(RuntimeError, match="ray cast failed"):
            caster.planes(105.0, True)
    finally:
        caster.close()


def test_the_outdoor_device_reports_render_times_and_shadow_casts():
    from drivers import open_device

    with open_device("sim://outdoor_small?fps=20&seed=3&start=2026-06-21T10:00:00Z") as device:
        sequence = -1
        for _ in range(3):
            frame = device.read(timeout=30.0, after=sequence)
            assert frame is not None
            sequence = frame.sequence
        counters, render = device.scene_counters(), device.render_figures()
    assert counters["casts_inline"] == 1 and counters["casts_ahead"] >= 1  # the next step, ahead
    assert counters["cast_wait_ms"] > 0
    assert render["renders"] >= 3 and render["longest_render_ms"] >= render["p99_render_ms"] > 0
    assert render["longest_render_cpu_ms"] > 0
