"""Per-pixel albedo where a surface is not uniform: after the per-surface
self-calibration, each sample pixel's albedo relative to its surface's, the median over the
calibration frames of observed / predicted (predicted with the surface albedo and each frame's
fitted light; saturated, black and cloud-shadowed samples left out), clipped to ``RATIO_RANGE``.

Stored beside the calibration file as ``<name>.albedo.npz`` (``pixels`` (n, 2) u, v; ``ratio``
(n, 3); ``size`` (width, height)), referenced by the file's optional ``albedo_map`` key; the
estimator multiplies the surface albedo of each of its samples by the ratio at its pixel (1 where
the map has none: the map covers the sample pixels of the calibration's sample count and seed)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.illumination.files import write_atomically
from appliance.estimators.illumination.pipeline import Illumination

RATIO_RANGE = (0.2, 5.0)  # a pixel's albedo within 1/5 to 5 times its surface's
MIN_FRAMES = 3  # frames a pixel needs to get a ratio (else 1)


def pixel_ratios(ill: Illumination, frames: list[tuple[np.ndarray, np.ndarray]], table: np.ndarray,
                 light: np.ndarray) -> np.ndarray:
    """(n_samples, 3) observed / predicted per sample, median over the frames; ``light``
    (frames, 2, 3) direct, ambient of each frame from the self-calibration."""
    from appliance.estimators.illumination.selfcal import FrameSet  # selfcal imports pipeline

    data = FrameSet(ill, frames, ill.bounce_gain)
    amb, dirc = data.columns(table)
    predicted = amb * light[:, None, 1] + dirc * light[:, None, 0]
    good = data.used & ~data.clouded(table, light)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(good[..., None] & (predicted > 1e-6), data.values / predicted, np.nan)
    counts = np.isfinite(ratio[..., 0]).sum(axis=0)
    with np.errstate(all="ignore"):
        median = np.nanmedian(ratio, axis=0) if len(frames) else np.full((len(data.surface), 3), np.nan)
    median = np.where((counts >= MIN_FRAMES)[:, None] & np.isfinite(median), median, 1.0)
    return np.clip(median, *RATIO_RANGE)


def map_path(calibration: Path) -> Path:
    return calibration.with_name(calibration.stem + ".albedo.npz")


def save_map(calibration: Path, ill: Illumination, ratio: np.ndarray) -> str:
    """Write the sidecar for the calibration file; returns its name (relative to the file)."""
    camera = ill.scene.camera
    buffer = io.BytesIO()
    np.savez_compressed(buffer, pixels=ill.samples.pixels.astype(np.int32), ratio=ratio.astype(np.float32),
                        size=np.array([camera.width, camera.height], np.int32))
    path = map_path(calibration)
    write_atomically(path, buffer.getvalue())
    return path.name


def load_map(calibration: Path, name: str, width: int, height: int) -> np.ndarray:
    """(height, width, 3) ratio image (1 where the map has no pixel); errors name the file."""
    path = Path(calibration).parent / name
    try:
        with np.load(path) as data:
            pixels, ratio, size = data["pixels"], data["ratio"], data["size"]
    except (OSError, ValueError, KeyError) as exc:
        raise ConfigError(f"albedo_map: cannot read {path}: {exc}", str(calibration)) from exc
    if tuple(int(v) for v in size) != (width, height):
        raise ConfigError(f"albedo_map: made for {size[0]}x{size[1]}, the camera is {width}x{height}",
                          str(calibration))
    if pixels.ndim != 2 or pixels.shape[1] != 2 or ratio.shape != (len(pixels), 3):
        raise ConfigError(f"albedo_map: {path} expected pixels (n, 2) and ratio (n, 3)", str(calibration))
    image = np.ones((height, width, 3))
    inside = (pixels[:, 0] >= 0) & (pixels[:, 0] < width) & (pixels[:, 1] >= 0) & (pixels[:, 1] < height)
    image[pixels[inside, 1], pixels[inside, 0]] = np.clip(ratio[inside], *RATIO_RANGE)
    return image
