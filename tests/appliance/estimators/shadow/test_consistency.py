import numpy as np
import pytest

from appliance.errors import ConfigError
from appliance.estimators.shadow import OBJECT, SHADOW
from appliance.estimators.shadow.classify import ShadowSegmenter
from appliance.estimators.shadow.consistency import (
    ConsistencyConfig,
    ShadowRatio,
    consistency_test,
    region_evidence,
)
from appliance.estimators.shadow.presets import preset

SHADOW_RATIO = np.array([0.65, 0.58, 0.55])  # B, G, R


def _learnt(config: ConsistencyConfig | None = None, count: int = 40) -> ShadowRatio:
    memory = ShadowRatio(config or ConsistencyConfig())
    rng = np.random.default_rng(0)
    logs = np.log(SHADOW_RATIO) + rng.normal(0, 0.02, (count, 3))
    memory.observe(logs, np.full(count, 200))
    return memory


def test_the_learnt_ratio_is_the_shadows_not_the_objects_among_them():
    memory = _learnt()
    assert memory.estimate() is not None
    # a third as many object regions of all sorts of ratios, larger ones among them
    rng = np.random.default_rng(1)
    memory.observe(np.log(rng.uniform(0.2, 0.9, (20, 3))), np.full(20, 300))
    memory._new = memory.config.min_regions  # recompute now
    np.testing.assert_allclose(np.exp(memory.estimate()), SHADOW_RATIO, atol=0.03)


def test_nothing_is_learnt_before_enough_regions():
    memory = ShadowRatio(ConsistencyConfig(min_regions=20))
    memory.observe(np.log(SHADOW_RATIO)[None, :].repeat(5, 0), np.full(5, 100))
    assert memory.estimate() is None


def _scene() -> dict[str, np.ndarray]:
    """Three shadow-labelled regions on a grey background: 1 a true shadow out on the ground,
    2 a patch of another ratio inside an object (dark clothing), 3 a patch of another ratio
    out on the ground (a penumbra rim: its outline is background)."""
    background = np.full((60, 90, 3), 120.0, np.float32)
    frame = background.copy()
    regions = np.zeros((60, 90), np.int32)
    fg = np.zeros((60, 90), bool)
    regions[40:50, 5:30], fg[40:50, 5:30] = 1, True
    frame[40:50, 5:30] *= SHADOW_RATIO
    fg[10:40, 40:60] = True  # the object: brighter than the ground, no candidate
    frame[10:40, 40:60] = 200.0
    regions[20:30, 45:55] = 2
    frame[20:30, 45:55] *= np.array([0.2, 0.2, 0.3])
    regions[40:50, 65:85], fg[40:50, 65:85] = 3, True
    frame[40:50, 65:85] *= np.array([0.9, 0.85, 0.85])
    return {"frame": frame.astype(np.uint8), "background": background, "regions": regions, "fg": fg}


def test_region_evidence_gives_ratios_sizes_and_object_share_of_the_outline():
    s = _scene()
    is_shadow = np.array([False, True, True, True])
    means, sizes, share = region_evidence(s["regions"], s["fg"], is_shadow, s["frame"], s["background"])
    assert sizes.tolist() == [0, 250, 100, 200]
    np.testing.assert_allclose(means[1], SHADOW_RATIO, atol=0.01)
    assert share[2] == 1.0  # inside its object
    assert share[1] == 0.0 and share[3] == 0.0  # outlined by the ground


def test_an_enclosed_region_of_another_ratio_becomes_object_and_the_others_stay_shadow():
    s = _scene()
    kept = consistency_test(s["frame"], s["background"], s["fg"], s["regions"],
                            np.array([False, True, True, True]), _learnt(), min_region=40)
    assert kept.tolist() == [False, True, False, True]


def test_without_the_outline_condition_the_ratio_alone_decides():
    s = _scene()
    memory = _learnt(ConsistencyConfig(enclosed=None))
    kept = consistency_test(s["frame"], s["background"], s["fg"], s["regions"],
                            np.array([False, True, True, True]), memory, min_region=40)
    assert kept.tolist() == [False, True, False, False]


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="enclosed"):
        ConsistencyConfig(enclosed=1.5)
    with pytest.raises(ConfigError, match="distance"):
        ConsistencyConfig(distance=0.0)
    with pytest.raises(ConfigError, match="memory"):
        ConsistencyConfig(memory=5, min_regions=20)


def test_the_segmenter_applies_the_switch(scene):
    """The conftest scene has a shadow (darker and bluer) and an object (new dark texture)
    beside it; with the switch on the labels still tell them apart, and the switch is read
    from the preset's overrides."""
    config = preset("best", {"consistency.on": True, "foreground.slow_rate": 0.0})
    assert config.consistency.on
    segmenter = ShadowSegmenter(config)
    fg = scene["shadow"] | scene["object"]
    for _ in range(30):  # long enough to learn the scene's shadow ratio
        result = segmenter.classify(scene["frame"], fg, scene["background"])
    assert segmenter.shadow_ratio.estimate() is not None
    labels = result.labels
    assert (labels[scene["shadow"]] == SHADOW).mean() > 0.8
    assert (labels[scene["object"]] == OBJECT).mean() > 0.8


def test_building_a_segmenter_with_the_test_on_compiles_the_kernel_for_frame_boxes():
    from appliance.estimators.shadow import consistency

    ShadowSegmenter(preset("best"))
    known = len(consistency.region_evidence.signatures)
    s = _scene()
    consistency_test(s["frame"], s["background"], s["fg"], s["regions"],
                     np.array([False, True, True, True]), _learnt(), min_region=40)
    assert len(consistency.region_evidence.signatures) == known  # nothing compiled in a frame
