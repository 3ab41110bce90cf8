"""Known illumination is recovered from simulated frames (rendered with one bounce of
interreflection, sRGB, noise, exposure steps, clouds and a moving ball), in both modes."""

import numpy as np

from appliance.estimators.illumination.sun import angle_between_deg


def test_known_sun_recovers_direct_and_ambient(frames, illumination):
    for image, epoch, truth in frames:
        estimate = illumination.estimate(image, epoch, "known")
        assert angle_between_deg(estimate.sun, truth["sun"]) < 0.01
        np.testing.assert_allclose(estimate.ambient, truth["ambient"], rtol=0.06)
        if truth["cloud"] > 0.2:
            assert estimate.status == "ok"
            np.testing.assert_allclose(estimate.direct, truth["direct"], rtol=0.06)
        assert estimate.n_lit + estimate.n_shadow > 250
        assert estimate.condition < 100


def test_unknown_sun_recovers_direction_and_light(frames, illumination):
    image, epoch, truth = frames[0]
    assert truth["cloud"] > 0.5
    estimate = illumination.estimate(image, epoch, "estimate")
    assert angle_between_deg(estimate.sun, truth["sun"]) < 2.0
    np.testing.assert_allclose(estimate.direct, truth["direct"], rtol=0.06)
    np.testing.assert_allclose(estimate.ambient, truth["ambient"], rtol=0.25)  # few shadowed samples here
    tracked = illumination.estimate(image, epoch, "estimate", prior=estimate.sun, search=False)
    assert angle_between_deg(tracked.sun, estimate.sun) < 0.5


def test_a_moving_object_barely_moves_the_estimate(frames, illumination):
    image, epoch, _ = frames[0]
    clean = illumination.estimate(image, epoch, "known")
    spoiled = image.copy()
    active = illumination.active(illumination.sun_at(epoch)[0])
    u, v = illumination.samples.pixels[active][::7].T  # one fitted sample in seven covered
    for x, y in zip(u, v, strict=True):
        spoiled[y - 1:y + 2, x - 1:x + 2] = (40, 200, 230)  # a bright yellow object
    moved = illumination.estimate(spoiled, epoch, "known")
    np.testing.assert_allclose(moved.direct, clean.direct, rtol=0.02)
    np.testing.assert_allclose(moved.ambient, clean.ambient, rtol=0.03)


def test_sun_below_horizon_and_hidden_are_reported(frames, illumination):
    image, epoch, _ = frames[0]
    night = illumination.estimate(image, epoch - 11 * 3600, "known")  # 23:00 local
    assert night.status == "sun_below_horizon" and np.all(night.direct == 0)
    amb, _, _ = illumination.model.columns(None)  # paint the samples lit by the sky alone
    codes = illumination.scene.camera.response.encode(amb * np.array([0.3, 0.32, 0.35]))
    overcast = image.copy()
    for (x, y), bgr in zip(illumination.samples.pixels, codes, strict=True):
        overcast[y - 1:y + 2, x - 1:x + 2] = np.rint(bgr).astype(np.uint8)
    hidden = illumination.estimate(overcast, epoch, "known")
    assert hidden.status == "sun_hidden"


def test_without_interreflection_the_ratio_is_off(sequence, frames):
    """The two-term model misjudges direct/ambient on frames rendered with a bounce."""
    from appliance.estimators.illumination.pipeline import Illumination
    from appliance.estimators.illumination.scene import load_scene

    plain = Illumination(load_scene(sequence / "scene.toml"), interreflection=False)
    image, epoch, truth = frames[0]
    estimate = plain.estimate(image, epoch, "known")
    ratio = estimate.direct / estimate.ambient
    assert np.all(np.abs(ratio / (truth["direct"] / truth["ambient"]) - 1) > 0.1)
    assert len(plain.samples) == 900 and plain.count == 300  # a pool three times the fit size
