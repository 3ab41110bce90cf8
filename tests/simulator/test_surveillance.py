import numpy as np
import pytest

from simulator.scenario import load_scenario, scene_class
from simulator.surveillance import SurveillanceScene


def make(**overrides):
    scenario = load_scenario("surveillance")
    return scene_class(scenario.scene)(scenario, 3, **overrides)


def test_scene_renders_8bit_colour_and_cdnet_truth():
    scene = make(width=160, height=120)
    assert isinstance(scene, SurveillanceScene)
    image = scene.render(6.0, 10)
    labels = scene.labels(6.0)
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8
    assert set(np.unique(labels)) <= {0, 50, 255}
    assert (labels == 255).any() and (labels == 50).any()
    assert not scene.labels(0.0).any()  # warm-up: an empty scene to learn


def test_shadow_is_darker_and_bluer_than_lit_ground():
    scene = make(width=160, height=120)
    sun, sky = scene.illuminants(0.0)
    lit, shade = sun + sky, sky
    assert shade.sum() < 0.5 * lit.sum()
    assert shade[0] / shade[2] > lit[0] / lit[2]  # B/R higher in shadow


def test_same_seed_same_frames():
    a, b = make(width=96, height=64), make(width=96, height=64)
    np.testing.assert_array_equal(a.render(5.0, 3), b.render(5.0, 3))


def _case(name, **overrides):
    from simulator.surveillance import open_scene

    return open_scene(name, 11, width=160, height=120, **overrides)


def test_bus_stop_waiters_stand_for_seconds_and_the_parked_car_is_background_until_it_leaves():
    scene = _case("surveillance-busstop")
    leave = float(scene.params["leave_s"])
    warm = float(scene.params.get("warmup_s", 4.0))
    waiters = [m for m in scene._movers if m.wait_at_s is not None]
    assert len(waiters) == int(scene.params["waiters"])
    waiter = waiters[0]
    number = scene._movers.index(waiter)
    during = [warm + waiter.wait_at_s + dt for dt in (1.0, 4.0, 8.0)]
    xs = [scene._position(number, waiter, t, 160, warm, 0) for t in during]
    assert max(xs) - min(xs) <= 2 * waiter.sway_px + 1e-6  # standing, shifting a little
    after = scene._position(number, waiter, warm + waiter.wait_at_s + waiter.wait_for_s + 2.0, 160, warm, 0)
    assert abs(after - xs[0]) > 10  # walked on
    # the parked car is in the picture from the first frame but labelled background ...
    _, drawn, cast, still = scene._layout(0.5)
    assert drawn.sum() > 300 and cast.any() and still[drawn].all()
    assert not scene.labels(0.5).any()
    # ... and object (with its shadow) once it drives off
    moving = scene.labels(leave + 0.5)
    assert (moving == 255).sum() > 300 and (moving == 50).any()


def test_in_a_buildings_shade_people_cast_no_labelled_shadow_and_are_darker():
    scene = _case("surveillance-shade")
    shaded = scene._sunlit < 0.5
    assert shaded.any() and (~shaded).any()
    labels = np.stack([scene.labels(t) for t in np.arange(5.0, 20.0, 0.5)])
    assert not (labels[:, shaded] == 50).any()
    assert (labels[:, ~shaded] == 50).any()
    assert (labels[:, shaded] == 255).any()  # people do walk into the shade


def test_indoor_shadows_darken_without_turning_bluer_and_the_lawn_is_grass():
    indoor = _case("surveillance-indoor")
    sun, sky = indoor.illuminants(0.0)
    lit = sun + sky
    assert sky[0] / sky[2] == pytest.approx(lit[0] / lit[2], rel=1e-6)
    lawn = _case("surveillance-lawn")._ground
    green = (lawn[..., 1] - lawn[..., 2]).mean(axis=1)  # G over R, per row
    assert (green[: int(0.75 * 120)] > 0.1).all() and (green[int(0.85 * 120):] < 0.05).all()
