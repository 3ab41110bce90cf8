import numpy as np
import pandas as pd
import pvlib
import pytest

from appliance.estimators.illumination.sun import (
    Site,
    angle_between_deg,
    solar_position,
    sun_vector,
    vector_angles,
)


def test_nrel_spa_reference_case():
    """Reda & Andreas (2004) test case: topocentric zenith 50.11162, azimuth 194.34024 deg."""
    times = pd.DatetimeIndex([pd.Timestamp("2003-10-17 12:30:30", tz="Etc/GMT+7")])
    site = Site(39.742476, -105.1786, 1830.14)
    az, el = solar_position(times, site, pressure_pa=82000.0, temperature_c=11.0, delta_t_s=67.0)
    assert abs((90.0 - el[0]) - 50.11162) < 1e-4
    assert abs(az[0] - 194.34024) < 1e-4


@pytest.mark.filterwarnings("ignore:DatetimeIndex.dayofyear:DeprecationWarning")
@pytest.mark.filterwarnings("ignore::Warning:pvlib.solarposition")
@pytest.mark.parametrize("iso, lat, lon", [
    ("2026-06-21T10:00:00+00:00", 57.0488, 9.9217),
    ("2026-03-20T12:00:00+00:00", 0.0, 0.0),
    ("2026-12-21T03:00:00+00:00", -33.86, 151.21),
])
def test_epoch_input_matches_pvlib_and_ephemeris(iso, lat, lon):
    stamp = pd.Timestamp(iso)
    site = Site(lat, lon, 0.0)
    az, el = solar_position(stamp.timestamp(), site)
    reference = pvlib.solarposition.spa_python(pd.DatetimeIndex([stamp]), lat, lon)
    assert az[0] == pytest.approx(reference["azimuth"].iloc[0], abs=1e-6)
    other = pvlib.solarposition.ephemeris(pd.DatetimeIndex([stamp]), lat, lon)
    assert el[0] == pytest.approx(other["apparent_elevation"].iloc[0], abs=0.05)
    assert az[0] == pytest.approx(other["azimuth"].iloc[0], abs=0.05)


def test_equinox_noon_on_the_equator_is_overhead():
    _az, el = solar_position(pd.Timestamp("2026-03-20T12:07:00Z").timestamp(), Site(0.0, 0.0))
    assert el[0] > 88.0


def test_north_offset_round_trip():
    v = sun_vector(135.0, 30.0, north_offset_deg=20.0)
    assert np.linalg.norm(v) == pytest.approx(1.0)
    # bearing 155 deg clockwise from scene +y: east of south in scene coordinates
    assert v[0] > 0 and v[1] < 0
    az, el = vector_angles(v, north_offset_deg=20.0)
    assert az == pytest.approx(135.0) and el == pytest.approx(30.0)
    moved = angle_between_deg(v, sun_vector(136.0, 30.0, 20.0))
    assert moved == pytest.approx(np.cos(np.radians(30)), abs=1e-3)


def test_sun_track_interpolates_spa_to_within_1e_5_deg():
    from appliance.estimators.illumination.sun import Site, SunTrack, solar_position, sun_vector

    for site in (Site(57.0488, 9.9217, 10.0), Site(-33.92, 18.42, 20.0)):
        track = SunTrack(site)
        times = 1782000000.0 + np.random.default_rng(3).uniform(0, 3 * 86400, 120)
        azimuth, elevation = solar_position(times, site)
        for t, az, el in zip(times, azimuth, elevation, strict=True):
            if el > 0:
                a2, e2 = track.angles(t)
                assert angle_between_deg(sun_vector(az, el), sun_vector(a2, e2)) < 1e-5
