"""Sun position from time and site (NREL SPA through pvlib), and scene-frame sun vectors.

Azimuth is in degrees clockwise from true north, elevation in degrees above the horizon
(apparent, with refraction). Scene coordinates: x east, y north, z up, unless the scene's
``north_offset_deg`` (angle from scene +y to true north, clockwise seen from above) says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import pvlib
from scipy.interpolate import CubicSpline

STANDARD_PRESSURE_PA = 101325.0


@dataclass(frozen=True, slots=True)
class Site:
    """Where the camera stands: degrees north and east, metres above sea level."""

    latitude: float
    longitude: float
    altitude_m: float = 0.0


def solar_position(times: float | np.ndarray | pd.DatetimeIndex, site: Site, *,
                   pressure_pa: float | None = None, temperature_c: float = 12.0,
                   delta_t_s: float = 67.0) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth_deg, elevation_deg) arrays for epoch seconds (or a DatetimeIndex).

    Pressure defaults to the standard atmosphere at the site's altitude."""
    if not isinstance(times, pd.DatetimeIndex):
        times = pd.DatetimeIndex(pd.to_datetime(np.atleast_1d(np.asarray(times, float)), unit="s",
                                                utc=True))
    if pressure_pa is None:
        pressure_pa = float(pvlib.atmosphere.alt2pres(site.altitude_m))
    frame = pvlib.solarposition.spa_python(times, site.latitude, site.longitude,
                                           altitude=site.altitude_m, pressure=pressure_pa,
                                           temperature=temperature_c, delta_t=delta_t_s)
    return frame["azimuth"].to_numpy(float), frame["apparent_elevation"].to_numpy(float)


def sun_vector(azimuth_deg: float | np.ndarray, elevation_deg: float | np.ndarray,
               north_offset_deg: float = 0.0) -> np.ndarray:
    """Unit vector(s) towards the sun in scene coordinates, shape (..., 3)."""
    bearing = np.radians(np.asarray(azimuth_deg, float) + north_offset_deg)
    elevation = np.radians(np.asarray(elevation_deg, float))
    return np.stack([np.sin(bearing) * np.cos(elevation), np.cos(bearing) * np.cos(elevation),
                     np.sin(elevation)], axis=-1)


def vector_angles(direction: np.ndarray, north_offset_deg: float = 0.0) -> tuple[float, float]:
    """(azimuth_deg from true north, elevation_deg) of a scene-frame direction."""
    x, y, z = np.asarray(direction, float) / np.linalg.norm(direction)
    azimuth = (np.degrees(np.arctan2(x, y)) - north_offset_deg) % 360.0
    return float(azimuth), float(np.degrees(np.arcsin(np.clip(z, -1.0, 1.0))))


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two directions in degrees (paper eq. 11)."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


class SunTrack:
    """Sun positions for one site by cubic interpolation between NREL SPA knots ``knot_s`` apart,
    computed a UTC day at a time (one vectorised SPA call instead of one per frame). Within
    ``EXACT_BELOW_DEG`` of the horizon, where refraction bends the path, SPA is called directly.
    Interpolation error with 3-minute knots: below 1e-5 deg (a test checks it against SPA)."""

    EXACT_BELOW_DEG = 4.0

    def __init__(self, site: Site, knot_s: float = 180.0) -> None:
        self.site, self.knot_s = site, knot_s
        self._days: dict[int, CubicSpline] = {}

    def _day(self, day: int) -> CubicSpline:
        if day not in self._days:
            if len(self._days) > 4:
                self._days.clear()
            knots = day * 86400.0 + np.arange(-3, 86400.0 / self.knot_s + 4) * self.knot_s
            azimuth, elevation = solar_position(knots, self.site)
            self._days[day] = CubicSpline(knots, sun_vector(azimuth, elevation))
        return self._days[day]

    def angles(self, epoch_s: float) -> tuple[float, float]:
        """(azimuth_deg, elevation_deg) at a time, as ``solar_position`` gives them."""
        vector = self._day(int(epoch_s // 86400.0))(epoch_s)
        azimuth, elevation = vector_angles(vector)
        if elevation < self.EXACT_BELOW_DEG:
            exact_azimuth, exact_elevation = solar_position(epoch_s, self.site)
            return float(exact_azimuth[0]), float(exact_elevation[0])
        return azimuth, elevation
