"""Self-calibration from grey 0.5 on a small site of the simulator's own renderer: dark tarmac
(albedo 0.06, far below the start, never in shadow in view) before two bright walls, and the
same time-lapse with half the view of one frame dimmed (a cloud's shadow, harsher)."""

import dataclasses

import cv2
import numpy as np
import pytest

from appliance.estimators.illumination.gauge import Gauge
from appliance.estimators.illumination.pipeline import Illumination
from appliance.estimators.illumination.scene import load_scene
from appliance.estimators.illumination.selfcal import self_calibrate
from appliance.harness.bench.illumination import disturb
from drivers.frames import read_manifest
from simulator import sites
from simulator.outdoor import write_sequence

SCENARIO = """spec = "1.0"
kind = "camera"
scene = "outdoor"
description = "test site: dark tarmac before two bright walls"

[device]
fps = 5.0
width = 640
height = 480
fx = 560.0
fy = 560.0

[scene_params]
site = "dark_tarmac"
latitude = -34.6
longitude = -58.38
altitude_m = 25.0
north_offset_deg = 150.0
sequence_start = "2026-12-21T09:00:00-03:00"
noise_dn = 2.0
cloud_period_s = 1e9
sky_period_s = 6000.0
exposure_period_s = 1e9
ball_period_s = 1500.0
interreflection = true
"""


def _dark_tarmac() -> sites.Layout:
    return [("tarmac", sites.box((100.0, 100.0, 0.2), (0.0, 10.0, -0.1)), True, (0.06, 0.065, 0.07)),
            ("render", sites.box((10.0, 1.0, 4.0), (-2.0, 14.0, 2.0), 10.0), True, (0.85, 0.80, 0.70)),
            ("stone", sites.box((1.0, 8.0, 3.0), (6.0, 9.0, 1.5), -20.0), True, (0.70, 0.74, 0.78))]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """8 frames at 160x120, 40 minutes apart; the scene with its true albedos and the frames."""
    out = tmp_path_factory.mktemp("dark_tarmac")
    (out / "dark_tarmac.toml").write_text(SCENARIO)
    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(sites.SITES, "dark_tarmac",
                      sites.Site(_dark_tarmac, (0.0, -8.0, 5.0), (0.0, 10.0, 1.0), (0.0, 5.0, 2.0, 1.5)))
        write_sequence(out, 8, seed=1, scenario=str(out / "dark_tarmac.toml"), interval=2400.0, scale=0.25)
    scene = load_scene(out / "scene.toml")
    frames = [(cv2.imread(str(p)), epoch) for p, _, epoch in read_manifest(out / "manifest.csv")]
    return scene, frames


def _calibrate(scene, frames, dimmed=None):
    """Gauged albedos (every surface from grey 0.5, grey world) and the truth on the same mean."""
    bare = dataclasses.replace(scene, surfaces=tuple(dataclasses.replace(s, albedo=None)
                                                     for s in scene.surfaces))
    start = np.array([[0.5] * 3 if s.diffuse else [np.nan] * 3 for s in scene.surfaces])
    ill = Illumination(bare, albedos=start, samples=150)
    lapse = [(disturb(image, "cloud_left", 0.3) if n == dimmed else image, ill.sun_at(epoch)[0])
             for n, (image, epoch) in enumerate(frames)]
    result = self_calibrate(ill, lapse, gauge=Gauge("grey"))
    rows = np.flatnonzero(result.samples > 0)
    truth = scene.albedos()[rows]
    return result, result.albedos[rows], truth * result.albedos[rows].mean(axis=0) / truth.mean(axis=0)


@pytest.fixture(scope="module")
def clean(site):
    return _calibrate(*site)


def test_a_dark_surface_far_from_the_grey_start_is_calibrated(site, clean):
    """Against grey 0.5 the sunlit tarmac reads far below the walls, as a cloud's shadow would:
    without a first albedo update from every sample it is left out of its own calibration (and
    comes out 5x too bright). With it every surface is within 3 % of the truth."""
    scene, _ = site
    result, found, truth = clean
    assert result.samples[[s.name for s in scene.surfaces].index("tarmac")] > 0
    np.testing.assert_allclose(found, truth, rtol=0.03)


def test_a_half_dimmed_frame_does_not_pull_the_calibration(site, clean):
    """Half of one frame's view at 0.3 of its light: the change test between frames takes that half
    out of its frame, and the frame gains no weight by agreeing with albedos it bent; the albedos
    stay within 1 % of the clean calibration's (it moved them 2-3 % when the frame weights followed
    the fit's residuals)."""
    _, found_clean, _ = clean
    result, found, _ = _calibrate(*site, dimmed=3)
    np.testing.assert_allclose(found, found_clean, rtol=0.01)
    assert result.changed > clean[0].changed
