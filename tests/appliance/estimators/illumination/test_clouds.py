"""Clouds: a cloud's shadow over part of the site is reported, and a passing cloud does not bend
the self-calibration (frames from the simulator's own renderer, the cloud's shadow a mask on its
sun part)."""

import dataclasses

import numpy as np
import pytest

from appliance.estimators.illumination.gauge import Gauge
from appliance.estimators.illumination.pipeline import Illumination
from appliance.estimators.illumination.scene import load_scene
from appliance.estimators.illumination.selfcal import self_calibrate
from simulator.outdoor import OutdoorScene
from simulator.scenario import load_scenario

from .conftest import START

TRUE = {"ground": (0.48, 0.45, 0.40), "brick": (0.42, 0.20, 0.14), "render": (0.70, 0.68, 0.62),
        "wall": (0.35, 0.40, 0.45)}


@pytest.fixture(scope="module")
def site():
    """The fixture sequence's site (same seed), without the ball, ray-cast tables built once."""
    scene = OutdoorScene(load_scenario("outdoor"), 2, start=START, scale=0.5)
    scene.ball = False
    scene.prepare()
    return scene


def _clouded(scene: OutdoorScene, t: float, index: int, covered: float
             ) -> tuple[np.ndarray, float, np.ndarray]:
    """(BGR frame, epoch, true direct) at scene time t with the left ``covered`` share of the
    image in a cloud's shadow."""
    c = scene.conditions(t)
    direct, ambient = c["direct"] * c["exposure"], c["ambient"] * c["exposure"]
    centre = scene.ball_centre(t)
    shape = (scene.camera.height, scene.camera.width, 3)
    sun_part = scene._fast_linear(c["epoch"], c["sun"], direct.astype(np.float32), np.zeros(3, np.float32),
                                  centre, np.empty(shape, np.float32))[..., ::-1]  # BGR -> RGB
    sky_part = scene._fast_linear(c["epoch"], c["sun"], np.zeros(3, np.float32), ambient.astype(np.float32),
                                  centre, np.empty(shape, np.float32))[..., ::-1]
    mask = np.ones(sun_part.shape[:2], np.float32)
    mask[:, : int(covered * mask.shape[1])] = 0.0
    image = scene.encode(sky_part + sun_part * mask[..., None], index)
    return image, scene.start_epoch + t, direct


@pytest.fixture(scope="module")
def cloud_frames(site):
    return [_clouded(site, t, i, 0.55) for i, t in enumerate((600.0, 1800.0))]


def test_a_cloud_shadow_over_part_of_the_site_is_reported(illumination, cloud_frames):
    for image, epoch, direct in cloud_frames:
        estimate = illumination.estimate(image, epoch, "known")
        assert estimate.status == "cloud_shadow"
        assert estimate.extra["cloud_shadowed"] > 0
        # the direct term is the sunlit part's (a plain fit gives about none: most of the sunlit
        # samples are in the cloud's shadow); the bounce under a cloud is not modelled: 15 %
        np.testing.assert_allclose(estimate.direct, direct, rtol=0.15)
        assert abs(estimate.direct[1] / direct[1] - 1) < 0.05


def test_without_a_cloud_the_same_frame_is_ok(illumination, site):
    image, epoch, direct = _clouded(site, 600.0, 0, 0.0)
    estimate = illumination.estimate(image, epoch, "known")
    assert estimate.status == "ok"
    np.testing.assert_allclose(estimate.direct, direct, rtol=0.1)


def test_a_passing_cloud_does_not_bend_the_self_calibration(sequence, frames, cloud_frames):
    scene = load_scene(sequence / "scene.toml")
    bare = dataclasses.replace(scene, surfaces=tuple(dataclasses.replace(s, albedo=None)
                                                     for s in scene.surfaces))
    diffuse = np.array([s.diffuse for s in scene.surfaces])
    start = np.where(diffuse[:, None], np.full((len(diffuse), 3), 0.5), np.nan)
    illumination = Illumination(bare, albedos=start)
    lapse = [(image, illumination.sun_at(epoch)[0]) for image, epoch, _ in frames]
    lapse += [(image, illumination.sun_at(epoch)[0]) for image, epoch, _ in cloud_frames]
    result = self_calibrate(illumination, lapse, gauge=Gauge("interreflection"))
    assert result.scale_source == "interreflection"
    for i, surface in enumerate(scene.surfaces):
        if surface.name in TRUE:
            np.testing.assert_allclose(result.albedos[i], TRUE[surface.name], rtol=0.05, err_msg=surface.name)
            assert np.all(result.albedo_sd[i] > 0)
    # the no-change test took the cloud-shadowed samples out of the clouded frames
    n = len(frames)
    assert result.changed > 0.02
    assert result.frame_weights.shape == (n + 2, 3)
