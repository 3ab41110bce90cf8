import csv

import numpy as np

from appliance.estimators.illumination.scene import load_scene
from drivers.frames import read_manifest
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
