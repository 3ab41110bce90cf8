import csv

import numpy as np

from appliance.estimators.illumination.scene import load_scene
from drivers.frames import read_manifest
from simulator.outdoor import BALL_ALBEDO, BALL_RADIUS, OutdoorScene
from simulator.outdoor_light import SHADOW_REUSE_RAD
from simulator.scenario import load_scenario, scene_class


def test_written_sequence_has_scene_manifest_truth(tmp_path, capsys):
    from appliance.cli import main

    sequence = tmp_path / "site"
    assert main(["simulate", "outdoor", "--out", str(sequence), "--frames", "3", "--seed", "4",
                 "--scale", "0.25", "--interval", "600"]) == 0
    assert "wrote 3 frames" in capsys.readouterr().out
    scene = load_scene(sequence / "scene.toml")
    assert [s.name for s in scene.surfaces][:2] == ["ground", "brick"]
    assert not scene.surfaces[-1].diffuse
    assert scene.camera.response.name == "srgb" and scene.camera.distortion[0] < 0
    rows = read_manifest(sequence / "manifest.csv")
    assert len(rows) == 3 and rows[1][2] - rows[0][2] == 600.0
    truth = list(csv.DictReader((sequence / "truth.csv").open()))
    assert {"sun_azimuth_deg", "direct_r", "ambient_b", "exposure", "cloud"} <= set(truth[0])


def test_outdoor_scene_is_registered_and_deterministic():
    scenario = load_scenario("outdoor")
    cls = scene_class(scenario.scene)
    a = cls(scenario, 5, start="2026-06-21T15:00:00+02:00", scale=0.25)
    b = cls(scenario, 5, start="2026-06-21T15:00:00+02:00", scale=0.25, interreflection=False)
    assert a.intrinsics.width == 160 and a.fps == 5.0
    frame = a.render(10.0, 1)
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, a.render(10.0, 1))
    brighter = a.linear(10.0) - b.linear(10.0)
    assert brighter.min() >= -1e-9 and brighter.mean() > 0.005  # the bounce only adds light
    assert 0.0 < a.truth(10.0)["cloud"] <= 1.0


def test_held_out_sites_write_scenes_the_estimator_can_use(tmp_path):
    from appliance.estimators.illumination.pipeline import Illumination
    from simulator.outdoor import write_sequence

    for name, first in (("outdoor_courtyard", "asphalt"), ("outdoor_street", "grass")):
        scene = write_sequence(tmp_path / name, 1, scenario=name, scale=0.25)
        loaded = load_scene(tmp_path / name / "scene.toml")
        assert loaded.surfaces[0].name == first and loaded.site.latitude == scene.latitude
        assert Illumination(loaded, samples=60).samples.surface.size >= 60


def _reference_linear(scene, t):
    """The frame by the per-pixel formula, every term recomputed (RGB): k (V A + S D + bounce),
    the ball's shadow tested for every shading point, the ball intersected for every pixel.
    Shadows, bounces and the ball's shadow are cast for the sun of the frame's shadow step
    (``shadow_sun``, within SHADOW_REUSE_RAD of the frame's sun), the ball lit by the frame's."""
    scene.prepare()
    c = scene.conditions(t)
    sun, centre = c["sun"], scene.ball_centre(t)
    cast = scene.shadow_sun(t)
    assert (cast is None) == (sun[2] <= 0)
    assert cast is None or np.linalg.norm(cast - sun) <= SHADOW_REUSE_RAD
    direct, ambient = c["direct"] * c["exposure"], c["ambient"] * c["exposure"]
    shade = scene._rays.sunlit(scene._points, scene._normals, cast) if cast is not None else 0 * scene._sky
    offset = scene._offset_points - centre
    b = offset @ (sun if cast is None else cast)
    in_ball_shadow = (b * b - (np.einsum("ij,ij->i", offset, offset) - BALL_RADIUS**2) > 0) & (b < 0)
    shade = shade * ~in_ball_shadow
    beta_a, beta_d = scene._bounce.terms(scene.albedos, cast)
    irradiance = scene._sky[:, None] * ambient + shade[:, None] * direct
    irradiance += (beta_a * ambient + beta_d * direct)[scene._block_of]
    image = np.tile(ambient, (len(scene._view), 1))
    image[scene._hit] = scene._k * irradiance
    origin = scene.camera.position
    to_ball = origin - centre
    b = scene._view @ to_ball
    disc = b**2 - (to_ball @ to_ball - BALL_RADIUS**2)
    distance = -b - np.sqrt(np.maximum(disc, 0))
    ball = (disc > 0) & (distance > 0) & (distance < scene._depth)
    normal = (origin + scene._view[ball] * distance[ball, None] - centre) / BALL_RADIUS
    lit = np.maximum(0.0, normal @ sun) if sun[2] > 0 else 0.0
    image[ball] = BALL_ALBEDO * ((0.5 + 0.5 * normal[:, 2:3]) * ambient + np.asarray(lit)[..., None] * direct)
    cam = scene.camera
    return image.reshape(cam.height, cam.width, 3), int(ball.sum()), int(in_ball_shadow.sum())


def test_the_fast_renderer_equals_the_per_pixel_formula():
    """sim://outdoor caches the light's shares per sun position and finds the ball's shadow and
    pixels among a few candidates: the frames are the per-pixel formula's."""
    scene = OutdoorScene(load_scenario("outdoor"), 2, start="2026-06-21T10:00:00Z", scale=0.25,
                         ball_period_s=60.0)
    shadows = balls = 0
    for t in np.linspace(0.0, 60.0, 13) + 1.7:  # 1.7 s after a shadow step's time
        reference, ball_pixels, shadowed = _reference_linear(scene, float(t))
        np.testing.assert_allclose(scene.linear(float(t)), reference, atol=2e-6, rtol=1e-5)
        balls, shadows = balls + ball_pixels, shadows + shadowed
        codes = np.take(scene._encode_lut, (np.clip(reference, 0, 1) * 16383 + 0.5).astype(int))[..., ::-1]
        expected = np.clip(codes + scene._noise[3 % len(scene._noise)] + 0.5, 0, 255).astype(np.uint8)
        frame = scene.render(float(t), 3)
        assert np.abs(frame.astype(int) - expected).max() <= 1  # roundings to the nearest differ at .5
        assert (frame != expected).mean() < 1e-3
    assert balls > 0 and shadows > 0  # the ball and its shadow were in view
