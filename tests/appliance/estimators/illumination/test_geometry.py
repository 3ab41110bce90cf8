from pathlib import Path

import numpy as np
import pytest
import trimesh

from appliance.estimators.illumination.geometry import SceneGeometry, pixel_rays, project
from appliance.estimators.illumination.scene import load_scene

SCENE = """
[camera]
width = 80
height = 60
fx = 70.0
fy = 70.0
cx = 40.0
cy = 30.0
distortion = [-0.1, 0.02, 0.001, -0.001, 0.0]
position = [0.0, -10.0, 3.0]
look_at = [0.0, 0.0, 1.0]
[[surfaces]]
mesh = "ground.ply"
albedo = [0.3, 0.3, 0.3]
[[surfaces]]
mesh = "wall.ply"
albedo = [0.5, 0.5, 0.5]
"""


@pytest.fixture(scope="module")
def scene_folder(tmp_path_factory) -> Path:
    folder: Path = tmp_path_factory.mktemp("geometry")
    ground = trimesh.creation.box(extents=(200, 200, 0.2))
    ground.apply_translation((0, 0, -0.1))
    ground.export(folder / "ground.ply")
    wall = trimesh.creation.box(extents=(40, 0.2, 20))
    wall.apply_translation((0, 5, 10))
    wall.export(folder / "wall.ply")
    (folder / "scene.toml").write_text(SCENE)
    return folder


@pytest.fixture(scope="module")
def geometry(scene_folder) -> SceneGeometry:
    return SceneGeometry(load_scene(scene_folder / "scene.toml"))


def test_open_ground_sees_the_whole_sky(geometry):
    points = np.array([[0.0, -150.0, 0.0], [60.0, 0.0, 0.0]])
    c = geometry.sky_visibility(points, np.tile([0.0, 0.0, 1.0], (2, 1)), rays=512)
    assert np.all(c > 0.97)


def test_foot_of_a_wall_sees_half_the_sky(geometry):
    point = np.array([[0.0, 4.9 - 1e-3, 0.02]])  # on the wall's face towards -y, just above ground
    c = geometry.sky_visibility(point, np.array([[0.0, -1.0, 0.0]]), rays=1024)
    assert c[0] == pytest.approx(0.5, abs=0.04)
    ground = geometry.sky_visibility(np.array([[0.0, 4.8, 0.0]]), np.array([[0.0, 0.0, 1.0]]), rays=1024)
    assert ground[0] == pytest.approx(0.5, abs=0.06)  # the wall hides half the sky dome's weight


def test_shadow_rays(geometry):
    points = np.array([[0.0, 8.0, 0.0], [0.0, -3.0, 0.0]])
    normals = np.tile([0.0, 0.0, 1.0], (2, 1))
    sun = np.array([0.0, 1.0, 1.0]) / np.sqrt(2)  # sun in the +y direction, behind the wall
    lit = geometry.sun_visible(points, normals, sun)
    assert lit.tolist() == [True, False]


def test_trimesh_fallback_engine_agrees(geometry):
    fallback = SceneGeometry(geometry.scene, engine="trimesh")
    assert fallback.engine == "trimesh"
    points = np.array([[0.0, 4.8, 0.0], [3.0, -2.0, 0.0]])
    normals = np.tile([0.0, 0.0, 1.0], (2, 1))
    np.testing.assert_allclose(fallback.sky_visibility(points, normals, rays=256),
                               geometry.sky_visibility(points, normals, rays=256), atol=1e-9)


def test_pixels_cast_through_the_distorted_lens(geometry):
    camera = geometry.scene.camera
    pixels = np.array([[5.0, 50.0], [40.0, 30.0], [70.0, 55.0]])
    origins, directions = pixel_rays(camera, pixels)
    points, normals, _surface, hit = geometry.cast(origins, directions)
    assert hit.all()
    np.testing.assert_allclose(project(camera, points), pixels, atol=1e-3)
    assert np.all(np.einsum("ij,ij->i", normals, directions) < 0)  # normals face the camera
    assert geometry.engine in ("embree", "trimesh")


WITHOUT_EMBREEX = """
import json, sys
sys.modules["embreex"] = None  # as on Linux ARM, where the platform marker leaves it out
import numpy as np
from appliance.estimators.illumination.geometry import SceneGeometry
from appliance.estimators.illumination.scene import load_scene
geometry = SceneGeometry(load_scene(sys.argv[1]))
points = np.array([[0.0, 4.8, 0.0], [3.0, -2.0, 0.0]])
normals = np.tile([0.0, 0.0, 1.0], (2, 1))
print(json.dumps([geometry.engine, geometry.sky_visibility(points, normals, rays=256).tolist()]))
"""


def test_embree_where_embreex_installs_and_the_rtree_engine_where_it_does_not(geometry, scene_folder):
    """Both ways of the platform marker: with embreex (x86_64 here) ``auto`` is Embree; with it
    missing, ``auto`` falls back to trimesh's rtree-based engine, with the same sky visibility."""
    import json
    import os
    import subprocess
    import sys
    from importlib.util import find_spec

    if find_spec("embreex") is not None:
        assert geometry.engine == "embree"
    done = subprocess.run([sys.executable, "-c", WITHOUT_EMBREEX, str(scene_folder / "scene.toml")],
                          capture_output=True, text=True, timeout=120, env={**os.environ})
    assert done.returncode == 0, done.stderr
    engine, sky = json.loads(done.stdout.splitlines()[-1])
    assert engine == "trimesh"
    points = np.array([[0.0, 4.8, 0.0], [3.0, -2.0, 0.0]])
    normals = np.tile([0.0, 0.0, 1.0], (2, 1))
    np.testing.assert_allclose(sky, geometry.sky_visibility(points, normals, rays=256), atol=1e-9)


def test_embreex_is_left_out_on_linux_arm_only():
    import tomllib

    from packaging.markers import Marker
    from packaging.requirements import Requirement

    pyproject = Path(__file__).resolve().parents[4] / "pyproject.toml"
    requirements = [Requirement(r) for r in tomllib.loads(pyproject.read_text())["project"]["dependencies"]]
    marker: Marker = next(r.marker for r in requirements if r.name == "embreex")
    assert any(r.name == "rtree" and r.marker is None for r in requirements)

    def installs(sys_platform: str, machine: str) -> bool:
        return marker.evaluate({"sys_platform": sys_platform, "platform_machine": machine})

    assert installs("linux", "x86_64") and installs("win32", "AMD64") and installs("darwin", "arm64")
    assert not installs("linux", "aarch64") and not installs("linux", "armv7l")
