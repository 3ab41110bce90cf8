import cv2
import numpy as np

from appliance.estimators.shadow import OBJECT, SHADOW
from appliance.estimators.shadow.classify import ShadowConfig, ShadowSegmenter
from appliance.estimators.shadow.presets import preset
from appliance.estimators.shadow.scale import NOMINAL_WIDTH, at_width, odd


def test_lengths_areas_and_gradients_scale_with_the_width():
    base = preset("best")
    double = at_width(base, 2 * NOMINAL_WIDTH)
    assert double.physics.margin == 2 * base.physics.margin
    assert double.javed.min_region == 4 * base.javed.min_region
    assert double.post.speckle_min == 4 * base.post.speckle_min
    assert double.javed.gradient_min == base.javed.gradient_min / 2
    assert double.foreground.median == odd(2 * base.foreground.median) == 11
    assert at_width(base, NOMINAL_WIDTH) == base
    assert odd(0) == 0 and odd(5.6) == 5 and odd(6.1) == 7


def test_the_same_view_sampled_twice_as_finely_is_labelled_alike(scene):
    fg = scene["shadow"] | scene["object"]

    def shares(factor: int) -> tuple[float, float]:
        size = (scene["frame"].shape[1] * factor, scene["frame"].shape[0] * factor)
        frame = cv2.resize(scene["frame"], size, interpolation=cv2.INTER_LINEAR)
        background = cv2.resize(scene["background"], size, interpolation=cv2.INTER_LINEAR)
        mask = cv2.resize(fg.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
        shadow = cv2.resize(scene["shadow"].astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
        obj = cv2.resize(scene["object"].astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
        labels = ShadowSegmenter(ShadowConfig(method="javed")).classify(frame, mask, background).labels
        return float((labels[shadow] == SHADOW).mean()), float((labels[obj] == OBJECT).mean())

    native, fine = shares(1), shares(2)
    assert native[0] > 0.9 and native[1] > 0.9
    assert fine[0] > 0.9 and fine[1] > 0.9
