"""Albedo calibration: from frames with known light, or self-calibrating from a time-lapse
(alternating least squares over per-surface albedos and per-frame light, fixed up to one scale
per channel), and optionally the camera response from an exposure series (OpenCV Debevec).

Calibration files are JSON, versioned (``format``/``version``) and written atomically."""

from __future__ import annotations

import csv
import json
from datetime import UTC, datetime
from pathlib import Path

import cv2
import numpy as np

from appliance.errors import ConfigError, FrameSourceError
from appliance.estimators.illumination.files import write_atomically
from appliance.estimators.illumination.pipeline import Illumination
from appliance.estimators.illumination.samples import Observations, observe
from appliance.estimators.illumination.scene import Scene
from appliance.estimators.illumination.solve import single_threaded_blas, solve_known
from drivers.frames import read_image

FORMAT = "fieldsense.illumination.calibration"
VERSION = 1
START_ALBEDO = 0.5


def save_calibration(path: Path, scene: Scene, albedos: np.ndarray, method: str, scale: str,
                     frames: int, response: str | None = None) -> None:
    body = {"format": FORMAT, "version": VERSION, "created": datetime.now(UTC).isoformat(),
            "scene": str(scene.path), "method": method, "scale": scale, "frames": frames,
            "response": response,
            "surfaces": [{"name": s.name, "albedo": [round(float(v), 6) for v in albedos[i]]}
                         for i, s in enumerate(scene.surfaces) if not np.isnan(albedos[i]).any()]}
    write_atomically(path, json.dumps(body, indent=2) + "\n")


def load_calibration(path: Path, scene: Scene) -> np.ndarray:
    """Albedo table (n_surfaces, 3): the file's values over the scene file's; errors name the key."""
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


def calibrate_self(illumination: Illumination, frames: list[tuple[np.ndarray, np.ndarray]],
                   rounds: int = 4, reference: float = START_ALBEDO) -> tuple[np.ndarray, np.ndarray]:
    """Self-calibration from a time-lapse of (image, sun vector): per-surface albedos and per-frame
    light together. A few rounds of alternating least squares (light per frame with the albedos
    fixed, then albedos with the light fixed) start a joint robust least-squares solve per
    channel over all of them (the problem is bilinear; ALS alone converges slowly). The bounce
    terms are refreshed between rounds. One scale per channel is free; it is fixed by the
    surfaces whose albedo the scene file gives (their mean keeps its value), else by making the
    mean albedo of the calibrated surfaces ``reference``. The bounce terms grow with the absolute
    albedo, so a wrong reference also bends the relative albedos a little (a few % on a bright
    site). Returns (albedos, light (frames, 2, 3))."""
    with single_threaded_blas():
        return _calibrate_self(illumination, frames, rounds, reference)


def _calibrate_self(illumination: Illumination, frames: list[tuple[np.ndarray, np.ndarray]],
                    rounds: int, reference: float) -> tuple[np.ndarray, np.ndarray]:
    table = illumination.model.albedos.copy()
    surfaces = np.unique(illumination.samples.surface)
    given = illumination.scene.albedos()[surfaces]
    anchors = ~np.isnan(given).any(axis=1)
    target = given[anchors].mean(axis=0) if anchors.any() else np.full(3, reference)
    table[surfaces] = np.where(anchors[:, None], given, target)
    observations = [observe(f[0], illumination.samples, illumination.scene.camera.response) for f in frames]
    suns = [f[1] for f in frames]
    light = np.zeros((len(frames), 2, 3))
    for round_ in range(rounds):
        illumination.set_albedos(table)
        for f, (sun, obs) in enumerate(zip(suns, observations, strict=True)):
            estimate = solve_known(illumination.model, obs, sun)
            light[f] = np.nan_to_num(estimate.direct), np.nan_to_num(estimate.ambient)
        if round_ == 0:
            pairs = []
            for f, (sun, obs) in enumerate(zip(suns, observations, strict=True)):
                amb, dirc, _ = illumination.model.columns(sun)
                irradiance, values = surface_fit((amb, dirc), (light[f, 0], light[f, 1]), obs,
                                                 illumination.model.k)
                pairs.append((irradiance, values, obs.used))
            table = _albedos_from(pairs, illumination.samples.surface, len(table), table)
        else:
            table, light = _joint_fit(illumination, observations, suns, table, light, surfaces)
        scale = target / (table[surfaces][anchors].mean(axis=0) if anchors.any()
                          else table[surfaces].mean(axis=0))
        table[surfaces] *= scale
        light /= scale
    return table, light


def _joint_fit(illumination: Illumination, observations: list[Observations], suns: list[np.ndarray],
               table: np.ndarray, light: np.ndarray, surfaces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Robust least squares per channel over (albedo per surface, A and D per frame), bounce fixed."""
    samples = illumination.samples
    owner = np.searchsorted(surfaces, samples.surface)
    k = table[samples.surface]
    geometry = []  # per frame: ambient and direct irradiance per unit A, D (n, 3), without albedo
    for sun in suns:
        amb, dirc, _ = illumination.model.columns(sun)
        geometry.append((amb / k, dirc / k))
    n_s, n_f = len(surfaces), len(suns)
    table, light = table.copy(), light.copy()
    for c in range(3):
        used = [obs.used for obs in observations]
        a = np.concatenate([g[0][u, c] for g, u in zip(geometry, used, strict=True)])
        d = np.concatenate([g[1][u, c] for g, u in zip(geometry, used, strict=True)])
        y = np.concatenate([obs.values[u, c] for obs, u in zip(observations, used, strict=True)])
        w = np.concatenate([obs.weights[u, c] for obs, u in zip(observations, used, strict=True)])
        s_idx = np.concatenate([owner[u] for u in used])
        f_idx = np.concatenate([np.full(u.sum(), f) for f, u in enumerate(used)])
        x0 = np.concatenate([table[surfaces, c], light[:, 1, c], light[:, 0, c]])
        x = _bilinear_fit(a, d, y, w, s_idx, f_idx, x0, n_s)
        table[surfaces, c], light[:, 1, c], light[:, 0, c] = x[:n_s], x[n_s:n_s + n_f], x[n_s + n_f:]
    return table, light


def _bilinear_fit(a: np.ndarray, d: np.ndarray, y: np.ndarray, w: np.ndarray, s_idx: np.ndarray,
                  f_idx: np.ndarray, x0: np.ndarray, n_s: int) -> np.ndarray:
    """Minimise sum rho(w (k_s (a A_f + d D_f) - y)) over x = (k per surface, A per frame, D per frame)."""
    from scipy.optimize import least_squares

    n_f = (len(x0) - n_s) // 2
    rows = np.arange(len(y))

    def residuals(x: np.ndarray) -> np.ndarray:
        k, amb, dirc = x[:n_s], x[n_s:n_s + n_f], x[n_s + n_f:]
        return w * (k[s_idx] * (a * amb[f_idx] + d * dirc[f_idx]) - y)

    def jacobian(x: np.ndarray) -> np.ndarray:
        k, amb, dirc = x[:n_s], x[n_s:n_s + n_f], x[n_s + n_f:]
        jac = np.zeros((len(y), len(x)))
        jac[rows, s_idx] = w * (a * amb[f_idx] + d * dirc[f_idx])
        jac[rows, n_s + f_idx] = w * k[s_idx] * a
        jac[rows, n_s + n_f + f_idx] = w * k[s_idx] * d
        return jac

    fit = least_squares(residuals, np.maximum(x0, 1e-4), jac=jacobian, bounds=(0.0, np.inf), loss="soft_l1",
                        f_scale=3.0, x_scale=np.maximum(x0, 1e-2), max_nfev=60)
    return fit.x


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
