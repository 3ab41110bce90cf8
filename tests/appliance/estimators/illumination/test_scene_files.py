from pathlib import Path

import pytest
import trimesh

from appliance.errors import ConfigError
from appliance.estimators.illumination.scene import load_scene

GOOD = """
north_offset_deg = 0.0
[camera]
width = 64
height = 48
fx = 60.0
fy = 60.0
cx = 32.0
cy = 24.0
position = [0.0, -12.0, 3.0]
look_at = [0.0, 0.0, 1.0]
response = "srgb"
[site]
latitude = 57.0
longitude = 9.9
[[surfaces]]
mesh = "ground.ply"
albedo = [0.3, 0.3, 0.3]
"""


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    trimesh.creation.box(extents=(10, 10, 0.1)).export(tmp_path / "ground.ply")
    return tmp_path


def _write(folder: Path, text: str) -> Path:
    path = folder / "scene.toml"
    path.write_text(text)
    return path


def test_good_scene_loads(folder):
    scene = load_scene(_write(folder, GOOD))
    assert scene.camera.width == 64 and scene.site.latitude == 57.0
    assert scene.surfaces[0].name == "ground" and scene.surfaces[0].diffuse
    assert scene.camera.response.name == "srgb"


@pytest.mark.parametrize("change, key", [
    (("fx = 60.0\n", ""), "camera.fx"),
    (("fx = 60.0", "fx = -1.0"), "camera.fx"),
    (("cy = 24.0", "cy = 24.0\nzoom = 2"), "camera.zoom"),
    (('response = "srgb"', "response = { gamma = 0 }"), "camera.response.gamma"),
    (('mesh = "ground.ply"', 'mesh = "missing.ply"'), "surfaces[0].mesh"),
    (("albedo = [0.3, 0.3, 0.3]", "albedo = [0.3, 0.3]"), "surfaces[0].albedo"),
    (("albedo = [0.3, 0.3, 0.3]", "albedo = [0.3, 0.3, 1.3]"), "surfaces[0].albedo"),
    (("latitude = 57.0", "latitude = 97.0"), "site.latitude"),
    (("look_at = [0.0, 0.0, 1.0]", "look_at = [0.0, -12.0, 3.0]"), "camera.look_at"),
    (("north_offset_deg = 0.0", 'north_offset_deg = "x"'), "north_offset_deg"),
    (("[[surfaces]]", "[[surface]]"), "surface"),
])
def test_bad_scene_names_the_key(folder, change, key):
    with pytest.raises(ConfigError) as info:
        load_scene(_write(folder, GOOD.replace(*change)))
    assert key in str(info.value)
    assert "scene.toml" in str(info.value)


def test_not_toml_names_the_file(folder):
    with pytest.raises(ConfigError, match=r"scene\.toml: not valid TOML"):
        load_scene(_write(folder, "camera = [\n"))
