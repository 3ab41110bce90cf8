"""The ratio model: the scene's shadow ratio learnt from the frames, and the split of a blob
from its attached shadow along the sun's direction."""

import numpy as np
import pytest

from appliance.errors import ConfigError
from appliance.estimators.shadow import OBJECT, SHADOW
from appliance.estimators.shadow.ratio import RatioConfig, RatioModel, SceneRatio

RATIO = np.array([0.55, 0.5, 0.45])  # B, G, R: shadows are bluer


def _scene(rng: np.random.Generator, dark_object: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Textured background, a box object with its shadow to the right (+x), labels all object."""
    background = 100.0 + 8.0 * rng.normal(0, 1, (60, 80, 3))
    frame = background.copy()
    frame[20:40, 50:70] *= RATIO  # the shadow: the background, darker by the ratio
    colour = (30.0, 28.0, 26.0) if dark_object else (40.0, 160.0, 200.0)
    frame[15:45, 30:50] = colour + rng.normal(0, 2.0, (30, 20, 3))
    labels = np.zeros((60, 80), np.uint8)
    labels[15:45, 30:50] = OBJECT
    labels[20:40, 50:70] = OBJECT
    return np.clip(frame, 0, 255).astype(np.uint8), background.astype(np.float32), labels


@pytest.mark.parametrize("dark_object", [False, True])
def test_the_split_along_the_sun_direction_finds_the_attached_shadow(dark_object: bool) -> None:
    rng = np.random.default_rng(1)
    model = RatioModel(RatioConfig(on=True, mode="split", min_samples=500))
    for _ in range(5):
        frame, background, labels = _scene(rng, dark_object)
        out = model.relabel(frame, background, labels, None, 0.0)
    assert (out[22:38, 52:68] == SHADOW).mean() > 0.95
    assert (out[15:45, 30:50] == OBJECT).mean() > 0.95


def test_the_learnt_ratio_is_the_shadows_not_the_dark_objects() -> None:
    rng = np.random.default_rng(2)
    learnt = SceneRatio(RatioConfig(min_samples=100))
    for _ in range(5):
        shadows = np.log(RATIO) + rng.normal(0, 0.02, (300, 3))
        objects = rng.uniform(-1.5, -0.2, (300, 3))  # dark objects of any colour
        learnt.observe(np.vstack([shadows, objects]))
    estimate = learnt.estimate(None)
    assert estimate is not None
    centre, tolerance = estimate
    assert np.allclose(np.exp(centre), RATIO, atol=0.03)
    assert tolerance < 0.15


def test_before_enough_samples_the_lights_ratio_is_used_and_nothing_without_it() -> None:
    learnt = SceneRatio(RatioConfig(min_samples=10_000))
    learnt.observe(np.log(np.full((50, 3), 0.5)))
    assert learnt.estimate(None) is None
    prior = np.log(RATIO)
    estimate = learnt.estimate(prior)
    assert estimate is not None and np.array_equal(estimate[0], prior)


def test_without_a_direction_it_is_learnt_from_the_region_tests_shadows() -> None:
    rng = np.random.default_rng(3)
    model = RatioModel(RatioConfig(on=True, mode="split", min_samples=500))
    for _ in range(5):
        frame, background, labels = _scene(rng, False)
        labels[20:30, 50:70] = SHADOW  # the region tests found half of the shadow
        out = model.relabel(frame, background, labels, None, None)
    assert (out[22:38, 52:68] == SHADOW).mean() > 0.9


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ConfigError):
        RatioConfig(mode="outline")
    with pytest.raises(ConfigError):
        RatioConfig(tolerance=0.0)


def test_recover_keeps_the_region_tests_shadows_and_adds_the_attached_ones() -> None:
    rng = np.random.default_rng(4)
    model = RatioModel(RatioConfig(on=True, mode="recover", min_samples=500))
    for _ in range(5):
        frame, background, labels = _scene(rng, True)
        labels[5:10, 0:10] = SHADOW  # a shadow the region tests found elsewhere
        out = model.relabel(frame, background, labels, None, 0.0)
    assert (out[22:38, 52:68] == SHADOW).mean() > 0.95
    assert (out[15:45, 30:50] == OBJECT).mean() > 0.95
    assert (out[5:10, 0:10] == SHADOW).all()


def _smooth_scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Textureless ground (noise only), a dark box object and its shadow to the right."""
    background = np.full((60, 80, 3), 100.0) + rng.normal(0, 1.0, (60, 80, 3))
    frame = background.copy()
    frame[20:40, 50:70] = background[20:40, 50:70] * RATIO
    frame[15:45, 30:50] = np.array((30.0, 28.0, 26.0)) + rng.normal(0, 2.0, (30, 20, 3))
    frame[15:45, 38:42] = (120.0, 120.0, 120.0)  # a bright trim line across the object
    labels = np.zeros((60, 80), np.uint8)
    labels[15:45, 30:50] = OBJECT
    labels[20:40, 50:70] = OBJECT
    return np.clip(frame, 0, 255).astype(np.uint8), background.astype(np.float32), labels


def test_physical_mode_learns_the_direction_from_its_own_ratio_evidence() -> None:
    """No region test and no light: the shadow side of each blob is where the shadow-like
    pixels lie, so the attached shadow on smooth ground is found and the object kept."""
    rng = np.random.default_rng(5)
    model = RatioModel(RatioConfig(on=True, mode="physical", min_samples=500))
    for _ in range(6):
        frame, background, labels = _smooth_scene(rng)
        out = model.relabel(frame, background, labels, None, None)
    assert (out[22:38, 52:68] == SHADOW).mean() > 0.95
    assert (out[15:45, 30:50] == OBJECT).mean() > 0.9


def test_agree_drops_region_shadows_whose_ratio_is_not_the_scenes() -> None:
    rng = np.random.default_rng(6)
    model = RatioModel(RatioConfig(on=True, mode="agree", min_samples=500))
    for _ in range(5):
        frame, background, labels = _scene(rng, False)
        labels[15:45, 30:50] = SHADOW  # the region tests called the coloured object shadow
        out = model.relabel(frame, background, labels, None, 0.0)
    assert (out[15:45, 30:50] == OBJECT).mean() > 0.95
    assert (out[22:38, 52:68] == SHADOW).mean() > 0.95


def test_texture_too_weak_to_show_in_shadow_is_no_evidence() -> None:
    """Background texture of 6 DN under a 0.5 shadow shows as 3 DN, near the noise: with
    ``texture_in_shadow`` it does not veto the shadow, without it the noisy copy does."""
    rng = np.random.default_rng(7)
    background = 100.0 + 6.0 * rng.normal(0, 1, (60, 80, 3))
    results = {}
    for in_shadow in (False, True):
        model = RatioModel(RatioConfig(on=True, mode="pixels", min_samples=500, texture_min=4.0,
                                       texture_in_shadow=in_shadow))
        for _ in range(5):
            frame = background.copy()
            frame[10:50, 10:70] = 50.0 + rng.normal(0, 3.0, (40, 60, 3))  # texture lost in noise
            labels = np.zeros((60, 80), np.uint8)
            labels[10:50, 10:70] = OBJECT
            out = model.relabel(np.clip(frame, 0, 255).astype(np.uint8), background.astype(np.float32),
                                labels, (0.5, 0.5, 0.5), None)
        results[in_shadow] = (out[12:48, 12:68] == SHADOW).mean()
    assert results[True] > 0.9 > results[False]
