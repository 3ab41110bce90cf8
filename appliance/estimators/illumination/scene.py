"""Scene files (``scene.toml``) and camera responses, with errors naming the key or line. The
format is described in ``docs/illumination.md``. Frame manifests are read by
``drivers.frames.read_manifest``."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.illumination.sun import Site

TOP_KEYS = {"north_offset_deg", "camera", "site", "surfaces"}
CAMERA_KEYS = {"width", "height", "fx", "fy", "cx", "cy", "distortion", "position", "look_at", "up",
               "camera_to_scene", "response"}
SITE_KEYS = {"latitude", "longitude", "altitude_m"}
SURFACE_KEYS = {"mesh", "diffuse", "albedo", "name"}


class Response:
    """A camera response: 8-bit code -> linear value in [0, 1], one lookup table per RGB channel."""

    def __init__(self, table: np.ndarray, name: str) -> None:
        self.table = np.asarray(table, float).reshape(256, 3)
        self.name = name
        self.slope = np.maximum(np.gradient(self.table, axis=0), 1e-6)  # d linear / d code

    @classmethod
    def srgb(cls) -> Response:
        v = np.arange(256) / 255.0
        lin = np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
        return cls(np.repeat(lin[:, None], 3, 1), "srgb")

    @classmethod
    def gamma(cls, gamma: float) -> Response:
        lin = (np.arange(256) / 255.0) ** gamma
        return cls(np.repeat(lin[:, None], 3, 1), f"gamma {gamma:g}")

    @classmethod
    def linear(cls) -> Response:
        return cls.gamma(1.0)

    @classmethod
    def from_file(cls, path: Path) -> Response:
        """A CSV ``code,r,g,b`` with 256 rows (what ``illumination calibrate --exposures`` writes)."""
        try:
            rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"camera.response: cannot read response file {path}: {exc}") from exc
        if rows.shape != (256, 4):
            raise ConfigError(f"camera.response: {path} must have 256 rows code,r,g,b")
        return cls(rows[:, 1:], str(path))

    def linearize(self, bgr: np.ndarray) -> np.ndarray:
        """HxWx3 BGR uint8 -> HxWx3 linear RGB float."""
        rgb = bgr[..., ::-1]
        return np.stack([self.table[rgb[..., c], c] for c in range(3)], axis=-1)

    def encode(self, linear_rgb: np.ndarray) -> np.ndarray:
        """Linear RGB -> 8-bit codes (the inverse lookup), as float (BGR order)."""
        out = np.empty(linear_rgb.shape, float)
        for c in range(3):
            out[..., 2 - c] = np.interp(linear_rgb[..., c], self.table[:, c], np.arange(256.0))
        return out


@dataclass(frozen=True)
class Camera:
    """Pinhole camera with OpenCV distortion; ``camera_to_scene`` maps OpenCV camera axes to scene."""

    width: int
    height: int
    matrix: np.ndarray
    distortion: np.ndarray
    camera_to_scene: np.ndarray
    response: Response

    @property
    def centre(self) -> np.ndarray:
        return self.camera_to_scene[:3, 3]


@dataclass(frozen=True)
class Surface:
    name: str
    mesh: Path
    diffuse: bool
    albedo: np.ndarray | None  # linear RGB, or None: from a calibration file


@dataclass(frozen=True)
class Scene:
    path: Path
    north_offset_deg: float
    camera: Camera
    site: Site | None
    surfaces: tuple[Surface, ...]

    def albedos(self) -> np.ndarray:
        """(n_surfaces, 3) albedos from the scene file, NaN where none is given."""
        return np.array([s.albedo if s.albedo is not None else [np.nan] * 3 for s in self.surfaces])


def look_at(position: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """4x4 camera-to-scene transform with OpenCV axes (x right, y down, z forward)."""
    z = target - position
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("look_at equals position")
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("up is parallel to the viewing direction")
    x = x / np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    pose[:3, 3] = position
    return pose


def _number(table: dict, key: str, path: str, *, positive: bool = False, default: Any = None) -> float:
    if key not in table:
        if default is not None:
            return default
        raise ValueError(f"{path}{key}: required (a number)")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{path}{key}: {value!r} is not a number")
    if positive and value <= 0:
        raise ValueError(f"{path}{key}: {value!r} must be positive")
    return float(value)


def _vector(table: dict, key: str, path: str, length: int) -> np.ndarray:
    value = table.get(key)
    if not isinstance(value, list) or len(value) != length or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        raise ValueError(f"{path}{key}: expected a list of {length} numbers, got {value!r}")
    return np.array(value, float)


def _unknown(table: dict, allowed: set[str], path: str) -> None:
    for key in table:
        if key not in allowed:
            raise ValueError(f"{path}{key}: unknown key; allowed: {', '.join(sorted(allowed))}")


def _response(value: Any, folder: Path) -> Response:
    if value == "linear":
        return Response.linear()
    if value == "srgb":
        return Response.srgb()
    if isinstance(value, dict):
        _unknown(value, {"gamma"}, "camera.response.")
        return Response.gamma(_number(value, "gamma", "camera.response.", positive=True))
    if isinstance(value, str):
        return Response.from_file(folder / value)
    raise ValueError(f"camera.response: {value!r} is not \"linear\", \"srgb\", {{ gamma = G }} or a file")


def _camera(raw: Any, folder: Path) -> Camera:
    if not isinstance(raw, dict):
        raise ValueError("camera: required table")
    _unknown(raw, CAMERA_KEYS, "camera.")
    p = "camera."
    width = int(_number(raw, "width", p, positive=True))
    height = int(_number(raw, "height", p, positive=True))
    matrix = np.array([[_number(raw, "fx", p, positive=True), 0, _number(raw, "cx", p)],
                       [0, _number(raw, "fy", p, positive=True), _number(raw, "cy", p)], [0, 0, 1]])
    distortion = _vector(raw, "distortion", p, 5) if "distortion" in raw else np.zeros(5)
    if "camera_to_scene" in raw:
        if {"position", "look_at", "up"} & set(raw):
            raise ValueError("camera.camera_to_scene: give either it or position/look_at/up, not both")
        pose = _vector(raw, "camera_to_scene", p, 16).reshape(4, 4)
        rotation = pose[:3, :3]
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4) or np.linalg.det(rotation) < 0:
            raise ValueError("camera.camera_to_scene: the upper-left 3x3 is not a rotation")
    else:
        position = _vector(raw, "position", p, 3)
        target = _vector(raw, "look_at", p, 3)
        up = _vector(raw, "up", p, 3) if "up" in raw else np.array([0.0, 0.0, 1.0])
        try:
            pose = look_at(position, target, up)
        except ValueError as exc:
            raise ValueError(f"camera.look_at: {exc}") from None
    response = _response(raw.get("response", "linear"), folder)
    return Camera(width, height, matrix, distortion, pose, response)


def _site(raw: Any) -> Site | None:
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ValueError("site: expected a table")
    _unknown(raw, SITE_KEYS, "site.")
    lat, lon = _number(raw, "latitude", "site."), _number(raw, "longitude", "site.")
    if not -90 <= lat <= 90:
        raise ValueError(f"site.latitude: {lat} is outside -90..90")
    if not -180 <= lon <= 180:
        raise ValueError(f"site.longitude: {lon} is outside -180..180")
    return Site(lat, lon, _number(raw, "altitude_m", "site.", default=0.0))


def _surfaces(raw: Any, folder: Path) -> tuple[Surface, ...]:
    if not isinstance(raw, list) or not raw:
        raise ValueError("surfaces: expected one or more [[surfaces]] tables")
    surfaces, names = [], set()
    for i, entry in enumerate(raw):
        p = f"surfaces[{i}]."
        if not isinstance(entry, dict):
            raise ValueError(f"surfaces[{i}]: expected a table")
        _unknown(entry, SURFACE_KEYS, p)
        mesh = entry.get("mesh")
        if not isinstance(mesh, str):
            raise ValueError(f"{p}mesh: required (a PLY, OBJ or glTF file relative to the scene file)")
        if not (folder / mesh).is_file():
            raise ValueError(f"{p}mesh: {folder / mesh} does not exist")
        diffuse = entry.get("diffuse", True)
        if not isinstance(diffuse, bool):
            raise ValueError(f"{p}diffuse: {diffuse!r} is not true or false")
        albedo = None
        if "albedo" in entry:
            albedo = _vector(entry, "albedo", p, 3)
            if np.any(albedo < 0) or np.any(albedo > 1):
                raise ValueError(f"{p}albedo: values must lie in 0..1")
        name = entry.get("name", Path(mesh).stem)
        if not isinstance(name, str) or name in names:
            raise ValueError(f"{p}name: {name!r} is not a unique string")
        names.add(name)
        surfaces.append(Surface(name, folder / mesh, diffuse, albedo))
    if not any(s.diffuse for s in surfaces):
        raise ValueError("surfaces: no surface has diffuse = true (nothing to measure light on)")
    return tuple(surfaces)


def load_scene(path: Path | str) -> Scene:
    """Parse and check a scene file; ConfigError names the key."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text("utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror}", str(path)) from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", str(path)) from exc
    try:
        _unknown(raw, TOP_KEYS, "")
        offset = _number(raw, "north_offset_deg", "", default=0.0)
        camera = _camera(raw.get("camera"), path.parent)
        surfaces = _surfaces(raw.get("surfaces"), path.parent)
        return Scene(path, offset, camera, _site(raw.get("site")), surfaces)
    except ValueError as exc:
        raise ConfigError(str(exc), str(path)) from None
