"""What the light says about a cast shadow (from the illumination estimate, paper 01).

A cast shadow on a surface is that surface lit by the sky (and bounce) alone, so per channel

    shadow / lit = A / (D cos(i) + A)

with D the direct and A the ambient intensity (linear camera units per unit albedo) and i the
sun's incidence angle; on level ground cos(i) = sin(sun elevation). Pixel values are gamma
encoded, so the ratio of pixel values is that ratio to the power 1/gamma. The shadow falls away
from the sun: for a camera looking along compass heading H at the ground, a ground direction of
azimuth a appears in the image along (sin(a - H), -cos(a - H)) (x right, y down).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from appliance.errors import ConfigError, FieldsenseError

RGB = tuple[float, float, float]
MIN_ELEVATION_DEG = 2.0  # below this the sun casts no usable ground shadow


@dataclass(frozen=True, slots=True)
class Light:
    """``ratio``: expected shadow / lit pixel-value ratio, B, G, R (None: unknown);
    ``direction_deg``: image direction object -> shadow (None: unknown)."""

    ratio: tuple[float, float, float] | None = None
    direction_deg: float | None = None


def shadow_ratio(direct_rgb: RGB, ambient_rgb: RGB, elevation_deg: float, gamma: float = 2.2) -> RGB:
    """Expected shadow / lit pixel-value ratio (B, G, R) on level ground."""
    cos_i = math.sin(math.radians(max(elevation_deg, MIN_ELEVATION_DEG)))
    linear = [a / max(d * cos_i + a, 1e-9) for d, a in zip(direct_rgb, ambient_rgb, strict=True)]
    b, g, r = (min(1.0, max(v, 1e-4)) ** (1.0 / gamma) for v in reversed(linear))
    return (b, g, r)


def image_direction(sun_azimuth_deg: float, heading_deg: float) -> float:
    """Image direction (deg, x right, y down) from an object to its shadow on the ground."""
    away = math.radians(sun_azimuth_deg + 180.0 - heading_deg)
    degrees = math.degrees(math.atan2(-math.cos(away), math.sin(away))) % 360.0
    return 0.0 if degrees > 360.0 - 1e-9 else degrees


def light_from_values(values: Mapping[str, float | str], heading_deg: float | None,
                      gamma: float = 2.2) -> Light:
    """A Light from the illumination estimate's values (its outputs or a CSV row): the ratio
    from ``direct_*``/``ambient_*`` and the elevation, the direction from the azimuth when the
    camera heading is known. A sun below ``MIN_ELEVATION_DEG`` gives no shadow: unknown light."""
    try:
        elevation = float(values["sun_elevation_deg"])
        azimuth = float(values["sun_azimuth_deg"])
        direct = tuple(float(values[f"direct_{c}"]) for c in "rgb")
        ambient = tuple(float(values[f"ambient_{c}"]) for c in "rgb")
    except (KeyError, ValueError) as exc:
        raise FieldsenseError(f"illumination values: {exc} missing or not a number") from exc
    if not elevation >= MIN_ELEVATION_DEG or not all(math.isfinite(v) for v in (*direct, *ambient)):
        return Light()
    ratio = shadow_ratio(direct, ambient, elevation, gamma)  # type: ignore[arg-type]  # three channels each, built above
    direction = None if heading_deg is None else image_direction(azimuth, heading_deg)
    return Light(ratio, direction)


def read_light_csv(path: Path, heading_deg: float | None, gamma: float = 2.2) -> dict[str, Light]:
    """The rows of an ``illumination estimate`` CSV keyed by the frame file's stem; rows whose
    status is not ``ok`` give an unknown Light."""
    try:
        with path.open(newline="", encoding="utf-8") as stream:
            rows = list(csv.DictReader(stream))
    except OSError as exc:
        raise ConfigError(f"--light {path}: {exc.strerror}") from exc
    needed = {"file", "sun_azimuth_deg", "sun_elevation_deg", "direct_r", "ambient_r", "status"}
    if not rows or not needed <= set(rows[0]):
        raise ConfigError(f"--light {path}: expected the `illumination estimate` columns "
                              f"({', '.join(sorted(needed))}, ...)")
    out: dict[str, Light] = {}
    for number, row in enumerate(rows, start=2):
        try:
            light = light_from_values(row, heading_deg, gamma) if row["status"] == "ok" else Light()
        except FieldsenseError as exc:
            raise ConfigError(f"--light {path} line {number}: {exc}") from None
        out[Path(row["file"]).stem] = light
    return out


def parse_numbers(text: str, count: int, option: str) -> tuple[float, ...]:
    """``"30,45"`` -> (30.0, 45.0); the wrong count or a non-number is a ConfigError."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"{option} {text!r}: expected {count} comma-separated numbers") from None
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{option} {text!r}: expected {count} comma-separated numbers")
    return values
