import csv
import json
import re

import cv2
import numpy as np
import pytest

from appliance.cli import main
from appliance.errors import ConfigError
from appliance.estimators.illumination.calibrate import FORMAT, camera_response, load_calibration
from appliance.estimators.illumination.scene import Response, load_scene

TRUE = {"ground": (0.48, 0.45, 0.40), "brick": (0.42, 0.20, 0.14), "render": (0.70, 0.68, 0.62),
        "wall": (0.35, 0.40, 0.45)}


@pytest.fixture(scope="module")
def bare_scene(sequence):
    """The sequence's scene file without albedos."""
    path = sequence / "scene_bare.toml"
    path.write_text(re.sub(r"^albedo = .*$\n", "", (sequence / "scene.toml").read_text(), flags=re.M))
    return path


def _albedos(path, scene_path):
    scene = load_scene(scene_path)
    table = load_calibration(path, scene)
    return {s.name: table[i] for i, s in enumerate(scene.surfaces) if s.name in TRUE}


def test_known_light_calibration_round_trip(sequence, bare_scene, tmp_path):
    cal = tmp_path / "cal.json"
    assert main(["illumination", "calibrate", "--scene", str(bare_scene), "--frames",
                 str(sequence / "manifest.csv"), "--known-light", str(sequence / "truth.csv"),
                 "--out", str(cal)]) == 0
    body = json.loads(cal.read_text())
    assert body["format"] == FORMAT and body["version"] == 1 and body["method"] == "known_light"
    for name, albedo in _albedos(cal, bare_scene).items():
        np.testing.assert_allclose(albedo, TRUE[name], rtol=0.04, err_msg=name)
    out = tmp_path / "light.csv"
    assert main(["illumination", "estimate", "--scene", str(bare_scene), "--frames",
                 str(sequence / "manifest.csv"), "--calibration", str(cal), "--out", str(out)]) == 0
    assert "ok" in out.read_text()
    assert not list(tmp_path.glob(".cal.json.*"))  # no temporary left behind


def test_self_calibration_finds_the_absolute_albedos_through_the_interreflection(sequence, bare_scene,
                                                                                 tmp_path):
    """Every albedo unknown, gauge interreflection: the bounce term fixes the per-channel scale that
    the two-term model leaves free, and each surface's uncertainty is written beside its albedo."""
    cal = tmp_path / "self.json"
    assert main(["illumination", "calibrate", "--scene", str(bare_scene), "--frames",
                 str(sequence / "manifest.csv"), "--gauge", "interreflection", "--out", str(cal)]) == 0
    for name, albedo in _albedos(cal, bare_scene).items():
        np.testing.assert_allclose(albedo, TRUE[name], rtol=0.05, err_msg=name)
    body = json.loads(cal.read_text())
    assert body["scale"] == "interreflection" and body["version"] == 1
    assert body["gauge"] == {"kind": "interreflection"} and "bounce_gain" not in body
    for entry in body["surfaces"]:
        assert len(entry["albedo_sd"]) == 3 and all(0 <= v < 0.05 for v in entry["albedo_sd"])


def test_grey_world_gauge_fixes_the_albedos_not_the_light_ratio(sequence, bare_scene, tmp_path):
    """A grey-world gauge: mean albedo as stated per channel, relative albedos as the truth's; the
    bounce's fitted strength (bounce_gain) keeps the direct/ambient ratio of the interreflection
    gauge, whatever the reference."""
    ratios = {}
    for gauge in ("interreflection", "grey:0.3"):
        cal = tmp_path / f"{gauge.replace(':', '_')}.json"
        args = [] if gauge == "grey" else ["--gauge", gauge]
        assert main(["illumination", "calibrate", "--scene", str(bare_scene), "--frames",
                     str(sequence / "manifest.csv"), *args, "--out", str(cal)]) == 0
        body = json.loads(cal.read_text())
        found = _albedos(cal, bare_scene)
        if gauge.startswith("grey"):
            reference = 0.3 if gauge == "grey:0.3" else 0.5
            assert body["gauge"] == {"kind": "grey", "reference": reference} and body["scale"] == "relative"
            assert len(body["bounce_gain"]) == 3 and len(body["bounce_gain_sd"]) == 3
            truth = np.array(list(TRUE.values()))
            for name, albedo in found.items():
                np.testing.assert_allclose(albedo / np.mean(list(found.values()), axis=0),
                                           np.array(TRUE[name]) / truth.mean(axis=0), rtol=0.03, err_msg=name)
        out = tmp_path / f"{gauge.replace(':', '_')}.csv"
        assert main(["illumination", "estimate", "--scene", str(bare_scene), "--frames",
                     str(sequence / "manifest.csv"), "--calibration", str(cal), "--out", str(out)]) == 0
        rows = list(csv.DictReader(out.open()))
        ratios[gauge] = np.array([[float(r[f"direct_{c}"]) / float(r[f"ambient_{c}"]) for c in "rgb"]
                                  for r in rows])
    np.testing.assert_allclose(ratios["grey:0.3"], ratios["interreflection"], rtol=1e-3)


def test_a_weak_time_lapse_is_warned_about(sequence, bare_scene, tmp_path, capsys):
    """Two frames ten minutes apart: too few frames and too little sun motion, said on stderr and
    kept in the file."""
    short = tmp_path / "short.csv"
    lines = (sequence / "manifest.csv").read_text().splitlines()
    short.write_text("\n".join([lines[0]] + [f"{sequence}/{line}" for line in lines[1:3]]) + "\n")
    cal = tmp_path / "short.json"
    assert main(["illumination", "calibrate", "--scene", str(bare_scene), "--frames", str(short),
                 "--out", str(cal)]) == 0
    err = capsys.readouterr().err
    assert "only 2 frames" in err and "the sun moved" in err
    body = json.loads(cal.read_text())
    assert body["gauge"] == {"kind": "grey", "reference": 0.5}  # the default without given albedos
    warnings = body["warnings"]
    assert any("only 2 frames" in w for w in warnings) and any("sun moved" in w for w in warnings)


def test_self_calibration_without_interreflection_is_relative(sequence, bare_scene, tmp_path):
    """Declared without a bounce term, the scale per channel stays free: mean albedo 0.5, relative."""
    cal = tmp_path / "plain.json"
    assert main(["illumination", "calibrate", "--scene", str(bare_scene), "--frames",
                 str(sequence / "manifest.csv"), "--no-interreflection", "--out", str(cal)]) == 0
    found = _albedos(cal, bare_scene)
    np.testing.assert_allclose(np.mean(list(found.values()), axis=0), 0.5, rtol=1e-3)
    assert json.loads(cal.read_text())["scale"] == "relative"


def test_self_calibration_anchored_by_one_known_albedo(sequence, bare_scene, tmp_path):
    anchored = bare_scene.with_name("scene_ground.toml")
    text = bare_scene.read_text().replace('mesh = "meshes/ground.ply"',
                                          'mesh = "meshes/ground.ply"\nalbedo = [0.48, 0.45, 0.40]')
    anchored.write_text(text)
    cal = tmp_path / "anchored.json"
    assert main(["illumination", "calibrate", "--scene", str(anchored), "--frames",
                 str(sequence / "manifest.csv"), "--out", str(cal)]) == 0
    for name, albedo in _albedos(cal, anchored).items():
        np.testing.assert_allclose(albedo, TRUE[name], rtol=0.05, err_msg=name)
    body = json.loads(cal.read_text())
    assert body["scale"] == "absolute" and body["gauge"] == {"kind": "known"}  # the default with albedos


def test_a_surface_gauge_needs_that_surface_s_albedo(bare_scene, tmp_path, sequence, capsys):
    """surface:NAME without the scene file giving NAME's albedo is an error naming it."""
    out = tmp_path / "x.json"
    code = main(["illumination", "calibrate", "--scene", str(bare_scene), "--frames",
                 str(sequence / "manifest.csv"), "--gauge", "surface:ground", "--out", str(out)])
    assert code != 0 and not out.exists()
    assert "surface:ground" in capsys.readouterr().err


def test_bad_calibration_files_name_the_key(sequence, tmp_path):
    scene = load_scene(sequence / "scene.toml")
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"format": FORMAT, "version": 9, "surfaces": []}))
    with pytest.raises(ConfigError, match="version"):
        load_calibration(path, scene)
    roof = [{"name": "roof", "albedo": [1, 1, 1]}]
    path.write_text(json.dumps({"format": FORMAT, "version": 1, "surfaces": roof}))
    with pytest.raises(ConfigError, match=r"surfaces\[0\]\.name"):
        load_calibration(path, scene)
    path.write_text("{")
    with pytest.raises(ConfigError, match="line 1"):
        load_calibration(path, scene)


def test_camera_response_from_an_exposure_series(tmp_path):
    srgb = Response.srgb()
    radiance = np.linspace(0.002, 1.0, 64 * 64).reshape(64, 64)
    rng = np.random.default_rng(0)
    radiance = rng.permutation(radiance.ravel()).reshape(64, 64)
    lines = ["file,exposure_s"]
    for i, exposure in enumerate((0.25, 0.5, 1.0, 2.0, 4.0)):
        linear = np.clip(np.repeat(radiance[..., None] * exposure, 3, axis=2), 0, 1)
        cv2.imwrite(str(tmp_path / f"e{i}.png"), np.rint(srgb.encode(linear)).astype(np.uint8))
        lines.append(f"e{i}.png,{exposure}")
    (tmp_path / "exposures.csv").write_text("\n".join(lines) + "\n")
    table = camera_response(tmp_path / "exposures.csv")
    recovered = table[40:220, 1] / table[128, 1]
    expected = srgb.table[40:220, 1] / srgb.table[128, 1]
    np.testing.assert_allclose(recovered, expected, rtol=0.15)
