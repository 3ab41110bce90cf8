"""Per-pixel albedo (issue 18): half the ground painted at 0.6 times its albedo in every frame."""

import csv
import json
import re
import shutil

import cv2
import numpy as np
import pytest

from appliance.cli import main
from appliance.estimators.illumination.calibrate import load_albedo_map, load_calibration
from appliance.estimators.illumination.geometry import SceneGeometry, pixel_rays
from appliance.estimators.illumination.pipeline import Illumination
from appliance.estimators.illumination.scene import load_scene
from drivers.frames import read_manifest

PAINT = 0.6


def _surface_of_pixels(scene, pixels):
    origins, directions = pixel_rays(scene.camera, pixels)
    _, _, surface, hit = SceneGeometry(scene).cast(origins, directions)
    return np.where(hit, surface, -1)


@pytest.fixture(scope="module")
def painted(sequence, tmp_path_factory):
    """The sequence with the ground's left half (u < width / 2) at PAINT times its albedo (the
    linear values scaled through the camera response) and a scene file without albedos."""
    out = tmp_path_factory.mktemp("painted")
    shutil.copytree(sequence, out, dirs_exist_ok=True)
    (out / "scene_bare.toml").write_text(
        re.sub(r"^albedo = .*$\n", "", (out / "scene.toml").read_text(), flags=re.M))
    scene = load_scene(out / "scene.toml")
    cam = scene.camera
    us, vs = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    pixels = np.column_stack([us.ravel(), vs.ravel()])
    ground = [s.name for s in scene.surfaces].index("ground")
    mask = ((_surface_of_pixels(scene, pixels) == ground) & (pixels[:, 0] < cam.width // 2))
    mask = mask.reshape(cam.height, cam.width)
    table = cam.response.table
    for path in sorted((out / "frames").glob("*.png")):
        bgr = cv2.imread(str(path))
        for c in range(3):  # BGR plane 2 - c is RGB channel c
            linear = table[bgr[..., 2 - c].astype(int), c] * PAINT
            code = np.clip(np.rint(np.interp(linear, table[:, c], np.arange(256))), 0, 255)
            bgr[..., 2 - c] = np.where(mask, code, bgr[..., 2 - c])
        cv2.imwrite(str(path), bgr)
    return out


@pytest.fixture(scope="module")
def calibrations(painted):
    """One self-calibration with the map, and the same file without its ``albedo_map`` key (as a
    file from before the map, or calibrated without ``--per-pixel``)."""
    cal = painted / "cal.json"
    assert main(["illumination", "calibrate", "--scene", str(painted / "scene_bare.toml"), "--frames",
                 str(painted / "manifest.csv"), "--out", str(cal), "--per-pixel"]) == 0
    body = json.loads(cal.read_text())
    assert (painted / body["albedo_map"]).is_file()
    old = painted / "old.json"
    del body["albedo_map"]
    old.write_text(json.dumps(body))
    return cal, old


def _errors(painted, calibration, tag):
    """Per frame the direct/ambient ratio's relative error (mean over RGB) and the rms residual."""
    out = painted / f"{tag}.csv"
    assert main(["illumination", "estimate", "--scene", str(painted / "scene_bare.toml"), "--frames",
                 str(painted / "manifest.csv"), "--calibration", str(calibration), "--out", str(out)]) == 0
    errors, residuals = [], []
    for row, truth in zip(csv.DictReader(out.open()), csv.DictReader((painted / "truth.csv").open()),
                          strict=True):
        ratio = [float(row[f"direct_{c}"]) / float(row[f"ambient_{c}"]) for c in "rgb"]
        true = [float(truth[f"direct_{c}"]) / float(truth[f"ambient_{c}"]) for c in "rgb"]
        errors.append(np.abs(np.array(ratio) / true - 1).mean())
        residuals.append(float(row["rms_residual"]))
    return np.median(errors), np.median(residuals)


def test_the_map_recovers_the_painted_patch(painted, calibrations):
    cal, _ = calibrations
    scene = load_scene(painted / "scene_bare.toml")
    ratio = load_albedo_map(cal, scene)
    assert ratio.shape == (scene.camera.height, scene.camera.width, 3)
    with np.load(painted / json.loads(cal.read_text())["albedo_map"]) as data:
        pixels = data["pixels"]
    ground = [s.name for s in scene.surfaces].index("ground")
    on_ground = _surface_of_pixels(scene, pixels) == ground
    half = scene.camera.width // 2
    patch = on_ground & (pixels[:, 0] < half - 2)
    rest = ~on_ground | (pixels[:, 0] > half + 2)
    values = ratio[pixels[:, 1], pixels[:, 0]]
    assert patch.sum() > 30
    np.testing.assert_allclose(np.median(values[patch], axis=0), PAINT, rtol=0.03)
    np.testing.assert_allclose(np.median(values[rest], axis=0), 1.0, atol=0.02)


def test_the_map_cuts_the_residual_and_keeps_the_ratio(painted, calibrations):
    cal, old = calibrations
    error_old, residual_old = _errors(painted, old, "old")
    error_map, residual_map = _errors(painted, cal, "map")
    assert residual_map < 0.6 * residual_old
    # the change test already keeps the painted half from bending the surface's albedo: the
    # map's gain is the residual; the ratio it gives must be no worse
    assert error_map < error_old + 0.25


def test_a_file_without_the_map_gives_what_it_gave_before(painted, calibrations):
    _, old = calibrations
    scene = load_scene(painted / "scene_bare.toml")
    assert load_albedo_map(old, scene) is None
    albedos = load_calibration(old, scene)
    before = Illumination(scene, albedos=albedos)  # the estimator before the map existed
    ones = Illumination(scene, albedos=albedos,
                        albedo_map=np.ones((scene.camera.height, scene.camera.width, 3)))
    path, _, epoch = read_manifest(painted / "manifest.csv")[3]
    image = cv2.imread(str(path))
    a, b = before.estimate(image, epoch), ones.estimate(image, epoch)
    np.testing.assert_array_equal(a.direct, b.direct)
    np.testing.assert_array_equal(a.ambient, b.ambient)


def test_a_bad_map_reference_names_the_file(painted, calibrations, tmp_path):
    from appliance.errors import ConfigError

    cal, _ = calibrations
    body = json.loads(cal.read_text())
    body["albedo_map"] = "missing.npz"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(body))
    with pytest.raises(ConfigError, match="albedo_map"):
        load_albedo_map(bad, load_scene(painted / "scene_bare.toml"))
