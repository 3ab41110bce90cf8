"""Albedo calibration: from frames with known light, or self-calibrating from a time-lapse
(``selfcal``: per-surface albedos and per-frame light, the per-channel scale fixed by the
interreflection or by albedos the scene file gives), and optionally the camera response from an
exposure series (OpenCV Debevec).

Calibration files are JSON, versioned (``format``/``version``) and written atomically."""

from __future__ import annotations

import csv
import json
from datetime import UTC, datetime
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import ConfigError, FrameSourceError
from appliance.estimators.illumination.albedo_map import load_map
from appliance.estimators.illumination.files import write_atomically
from appliance.estimators.illumination.pipeline import Illumination
from appliance.estimators.illumination.samples import Observations, observe
from appliance.estimators.illumination.scene import Scene
from drivers.frames import read_image

FORMAT = "fieldsense.illumination.calibration"
VERSION = 1
START_ALBEDO = 0.5


def save_calibration(path: Path, scene: Scene, albedos: np.ndarray, method: str, scale: str,
                     frames: int, response: str | None = None, albedo_sd: np.ndarray | None = None,
                     albedo_map: str | None = None, gauge: dict | None = None,
                     warnings: tuple[str, ...] = (), bounce_gain: np.ndarray | None = None,
                     bounce_gain_sd: np.ndarray | None = None) -> None:
    """``scale``: absolute (known light or albedos given), interreflection (self-calibrated, the
    scale fixed by the bounce term) or relative (no bounce term: mean albedo 0.5). ``albedo_sd``
    adds each surface's standard deviation (optional key, ignored by ``load_calibration``);
    ``albedo_map`` names the per-pixel sidecar (optional key, read by ``load_albedo_map``);
    ``gauge`` (self-calibrated) the reference that fixed the common scale (``Gauge.describe``) and
    ``warnings`` why the time-lapse may have calibrated poorly, ``bounce_gain`` (and its sd) the
    per-channel factor on the albedos the bounce is made for (optional keys; absent: 1)."""
    entries = []
    for i, s in enumerate(scene.surfaces):
        if np.isnan(albedos[i]).any():
            continue
        entry = {"name": s.name, "albedo": [round(float(v), 6) for v in albedos[i]]}
        if albedo_sd is not None and not np.isnan(albedo_sd[i]).any():
            entry["albedo_sd"] = [round(float(v), 6) for v in albedo_sd[i]]
        entries.append(entry)
    body = {"format": FORMAT, "version": VERSION, "created": datetime.now(UTC).isoformat(),
            "scene": str(scene.path), "method": method, "scale": scale, "frames": frames,
            "response": response, "surfaces": entries}
    if albedo_map is not None:
        body["albedo_map"] = albedo_map
    if gauge is not None:
        body["gauge"] = gauge
    if warnings:
        body["warnings"] = list(warnings)
    if bounce_gain is not None and not np.allclose(bounce_gain, 1.0):
        body["bounce_gain"] = [round(float(v), 6) for v in bounce_gain]
        if bounce_gain_sd is not None:
            body["bounce_gain_sd"] = [round(float(v), 6) for v in bounce_gain_sd]
    write_atomically(path, json.dumps(body, indent=2) + "\n")


def load_calibration(path: Path, scene: Scene) -> np.ndarray:
    """Albedo table (n_surfaces, 3): the file's values over the scene file's; errors name the key."""
    return _surfaces(_read(path), str(path), scene)


def load_bounce_gain(path: Path) -> np.ndarray | None:
    """The file's per-channel bounce gain (``Illumination(bounce_gain=)``), or None when it has none."""
    value = _read(path).get("bounce_gain")
    if value is None:
        return None
    if not (isinstance(value, list) and len(value) == 3 and all(isinstance(v, int | float) and v > 0
                                                                 for v in value)):
        raise ConfigError("bounce_gain: expected 3 positive numbers", str(path))
    return np.array(value, float)


def load_albedo_map(path: Path, scene: Scene) -> np.ndarray | None:
    """The file's per-pixel albedo map (height, width, 3) relative to each surface's albedo, or
    None when it has none (files before it, or calibrated without ``--per-pixel``)."""
    name = _read(path).get("albedo_map")
    if name is None:
        return None
    if not isinstance(name, str):
        raise ConfigError("albedo_map: expected a file name", str(path))
    return load_map(Path(path), name, scene.camera.width, scene.camera.height)


def _read(path: Path) -> dict:
    """The calibration file's body, format and version checked."""
    source = str(path)
    try:
        body = json.loads(Path(path).read_text("utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror}", source) from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"not valid JSON: line {exc.lineno}: {exc.msg}", source) from exc
    if not isinstance(body, dict) or body.get("format") != FORMAT:
        raise ConfigError(f"format: expected {FORMAT!r}", source)
    if body.get("version") != VERSION:
        raise ConfigError(f"version: {body.get('version')!r} is not supported (expected {VERSION})", source)
    return body


def _surfaces(body: dict, source: str, scene: Scene) -> np.ndarray:
    names = {s.name: i for i, s in enumerate(scene.surfaces)}
    table = scene.albedos()
    entries = body.get("surfaces")
    if not isinstance(entries, list):
        raise ConfigError("surfaces: expected a list", source)
    for n, entry in enumerate(entries):
        name = entry.get("name") if isinstance(entry, dict) else None
        if name not in names:
            raise ConfigError(f"surfaces[{n}].name: {name!r} is not a surface of {scene.path}", source)
        albedo = entry.get("albedo")
        if not isinstance(albedo, list) or len(albedo) != 3:
            raise ConfigError(f"surfaces[{n}].albedo: expected 3 numbers", source)
        table[names[name]] = albedo
    return table


def surface_fit(model_columns: tuple[np.ndarray, np.ndarray], light: tuple[np.ndarray, np.ndarray],
                obs: Observations, k_current: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample irradiance E (n,3) and values P (n,3) for one frame, so that P = k E."""
    amb, dirc = model_columns
    with np.errstate(invalid="ignore", divide="ignore"):
        irradiance = (amb * light[1] + dirc * light[0]) / k_current
    return irradiance, obs.values


def _albedos_from(pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray]], surface: np.ndarray,
                  n_surfaces: int, previous: np.ndarray) -> np.ndarray:
    """Per surface and channel, the robust ratio P / E: least squares after dropping outliers."""
    irr = np.concatenate([p[0] for p in pairs])
    val = np.concatenate([p[1] for p in pairs])
    used = np.concatenate([p[2] for p in pairs])
    owner = np.tile(surface, len(pairs))
    albedos = previous.copy()
    for s in range(n_surfaces):
        mask = (owner == s) & used
        if mask.sum() < 5:
            continue
        for c in range(3):
            e, p = irr[mask, c], val[mask, c]
            ratio = np.median(p / np.maximum(e, 1e-9))
            keep = np.abs(p - ratio * e) < 3 * 1.4826 * np.median(np.abs(p - ratio * e)) + 1e-6
            albedos[s, c] = float((p[keep] * e[keep]).sum() / max((e[keep] ** 2).sum(), 1e-12))
    return albedos


def calibrate_known(illumination: Illumination,
                    frames: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                    rounds: int = 4) -> np.ndarray:
    """Albedos from frames (image, sun vector, direct rgb, ambient rgb) with known light."""
    albedos = illumination.model.albedos.copy()
    observations = [observe(f[0], illumination.samples, illumination.scene.camera.response) for f in frames]
    for _ in range(rounds):
        illumination.set_albedos(albedos)
        pairs = []
        for (_, sun, direct, ambient), obs in zip(frames, observations, strict=True):
            amb, dirc, _ = illumination.model.columns(sun)
            irradiance, values = surface_fit((amb, dirc), (direct, ambient), obs, illumination.model.k)
            pairs.append((irradiance, values, obs.used))
        albedos = _albedos_from(pairs, illumination.samples.surface, len(albedos), albedos)
    return albedos


def camera_response(exposures: Path) -> np.ndarray:
    """(256, 3) RGB response (code -> linear, 1 at code 255 on average) from an exposure series."""
    images, times = [], []
    try:
        rows = list(csv.reader(exposures.read_text("utf-8").splitlines()))
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror}", str(exposures)) from exc
    for number, row in enumerate(rows[1:], start=2):
        try:
            seconds = float(row[1])
        except (IndexError, ValueError):
            raise ConfigError(f"line {number}: expected file,exposure_s", str(exposures)) from None
        try:
            images.append(read_image(exposures.parent / row[0].strip()))
        except FrameSourceError as exc:
            raise ConfigError(f"line {number}: {exc}", str(exposures)) from exc
        times.append(seconds)
    if len(images) < 2:
        raise ConfigError("an exposure series needs at least two images", str(exposures))
    curve = cv2.createCalibrateDebevec().process(images, np.array(times, np.float32))  # (256, 1, 3) BGR
    rgb = curve[:, 0, ::-1].astype(float)
    return rgb / rgb[255].mean()
