import cv2
import numpy as np
import pytest

from appliance.estimators.shadow.enhance import ratio_distance
from appliance.estimators.shadow.light import image_direction, light_from_values, read_light_csv, shadow_ratio
from simulator.surveillance import open_scene, write_clip


def test_shadow_ratio_is_ambient_over_direct_plus_ambient():
    # sun at 30 deg: level ground gets half the direct light
    b, g, r = shadow_ratio((2.0, 1.0, 0.5), (1.0, 1.0, 1.0), 30.0, gamma=1.0)
    assert (r, g, b) == pytest.approx((1 / 2, 1 / 1.5, 1 / 1.25))
    assert shadow_ratio((2.0, 1.0, 0.5), (1.0, 1.0, 1.0), 30.0, gamma=2.0)[2] == pytest.approx(0.5 ** 0.5)
    assert b > r  # a blue sky and a redder sun: shadows are bluer


def test_shadow_falls_away_from_the_sun_in_the_image():
    # the camera looks north (heading 0)
    assert image_direction(180.0, 0.0) == pytest.approx(270.0)  # sun behind it: shadows point away (up)
    assert image_direction(0.0, 0.0) == pytest.approx(90.0)  # sun ahead: shadows come towards it (down)
    assert image_direction(270.0, 0.0) == pytest.approx(0.0)  # sun in the west: shadows to the right (east)
    assert image_direction(270.0, 90.0) == pytest.approx(270.0)  # looking east: that shadow points away


def test_no_usable_sun_gives_an_unknown_light():
    light = {f"{k}_{c}": 1.0 for k in ("direct", "ambient") for c in "rgb"}
    values = {"sun_azimuth_deg": 90, "sun_elevation_deg": -5, **light}
    assert light_from_values(values, 0.0).ratio is None


def test_the_simulators_true_light_predicts_its_shadows(tmp_path):
    clip = write_clip(tmp_path, frames=1, seed=4, width=240, height=160)
    lights = read_light_csv(clip / "light.csv", heading_deg=0.0)
    scene = open_scene("surveillance", 4, width=240, height=160)
    t = 7.0
    light = light_from_values(scene.light_truth(t), heading_deg=0.0)
    assert lights["in000001"].ratio == pytest.approx(
        light_from_values(scene.light_truth(0.0), 0.0).ratio, rel=1e-4)
    frame = scene.render(t, 1).astype(np.float32)
    empty = scene.render(0.0, 2).astype(np.float32)  # no movers before warm-up: the background
    truth = scene.labels(t)
    regions = np.zeros(truth.shape, np.int32)
    regions[cv2.erode((truth == 50).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0] = 1  # no rim
    regions[truth == 255] = 2
    distance = ratio_distance(frame, empty, regions, light.ratio)
    assert distance[1] < 0.1 < distance[2]
    assert light.direction_deg == pytest.approx(float(scene.params["shadow_direction_deg"]), abs=1e-6)


def test_without_a_light_the_ratio_is_learnt_from_regions_labelled_shadow(scene):
    from appliance.estimators.shadow.classify import ShadowConfig, ShadowSegmenter
    from appliance.estimators.shadow.enhance import LightConfig

    segmenter = ShadowSegmenter(ShadowConfig(method="javed", light=LightConfig(learn=True, learn_regions=3)))
    fg = scene["shadow"] | scene["object"]
    regions = np.zeros(fg.shape, np.int32)
    regions[scene["shadow"]] = 1
    regions[scene["object"]] = 2
    is_shadow = np.array([False, True, False])
    learnt = [segmenter._learnt_ratio(scene["frame"], scene["background"], regions, is_shadow)
              for _ in range(3)]
    assert learnt[0] is None and learnt[1] is None
    assert learnt[2] == pytest.approx((0.6, 0.5, 0.45), abs=0.02)  # the shadow's B, G, R darkening
