import numpy as np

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
