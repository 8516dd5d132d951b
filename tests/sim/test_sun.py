"""The sun's position and daylight (vtr_cli/sim/sun.py) against known values."""

import math

import numpy as np
import pytest

from vtr_cli.sim.sun import Sun, daylight_hours, declination_deg, sun_at


def test_midsummer_at_50_north():
    """Day 172 (21 June) at 50 N: the noon sun stands 90 - 50 + 23.44 deg high (the solstice's
    declination is the axial tilt), due south; the day lasts 16 h 22 min in the almanac, which
    counts sunrise at the sun's upper limb with refraction (-0.83 deg, about 6.5 min at each end
    at this latitude), so the geometric day is about 13 min shorter."""
    noon = sun_at(50.0, 172, 12.0)
    assert noon.elevation_deg == pytest.approx(90.0 - 50.0 + 23.44, abs=0.01)
    assert noon.azimuth_deg == pytest.approx(180.0, abs=1e-6)
    rise, set_ = daylight_hours(50.0, 172)
    assert rise == pytest.approx(4.0, abs=0.15) and set_ == pytest.approx(20.0, abs=0.15)
    assert set_ - rise == pytest.approx(16.37 - 0.22, abs=0.05)
    assert sun_at(50.0, 172, rise).elevation_deg == pytest.approx(0.0, abs=1e-6)


def test_equinox_and_southern_hemisphere():
    """Near the March equinox (day 80, 21 March) the declination is within 1 deg of 0 and the
    day lasts 12 h everywhere (to the 4 min one degree of declination moves it at 50 deg); in
    the south the noon sun stands due north."""
    assert abs(declination_deg(80)) < 1.0
    rise, set_ = daylight_hours(-35.0, 80)
    assert rise == pytest.approx(6.0, abs=0.1) and set_ == pytest.approx(18.0, abs=0.1)
    assert sun_at(-35.0, 172, 12.0).azimuth_deg == pytest.approx(0.0, abs=1e-6)
    assert sun_at(-35.0, 172, 12.0).elevation_deg == pytest.approx(90 - 35 - 23.44, abs=0.01)


def test_the_sun_rises_east_and_sets_west_symmetrically():
    """Morning sun in the east (azimuth 0-180, x east > 0), afternoon in the west, mirrored
    about solar noon; the direction vector agrees with elevation and azimuth."""
    for h in (6.0, 9.0, 11.0):
        am, pm = sun_at(50.0, 172, h), sun_at(50.0, 172, 24.0 - h)
        assert 0.0 < am.azimuth_deg < 180.0 < pm.azimuth_deg < 360.0
        assert am.direction[0] > 0.0 > pm.direction[0]
        assert am.elevation_deg == pytest.approx(pm.elevation_deg, abs=1e-9)
        assert am.azimuth_deg == pytest.approx(360.0 - pm.azimuth_deg, abs=1e-9)
        el, az = math.radians(am.elevation_deg), math.radians(am.azimuth_deg)
        np.testing.assert_allclose(am.direction, [math.cos(el) * math.sin(az),
                                                  math.cos(el) * math.cos(az), math.sin(el)],
                                   atol=1e-12)
    assert sun_at(50.0, 172, 16.0).elevation_deg < sun_at(50.0, 172, 14.0).elevation_deg


def test_polar_day_and_night():
    """Beyond the polar circle (66.56 deg) the midsummer sun never sets, the midwinter sun
    never rises."""
    assert daylight_hours(70.0, 172) == (0.0, 24.0)
    rise, set_ = daylight_hours(70.0, 355)
    assert rise == set_
    assert sun_at(70.0, 355, 12.0).elevation_deg < 0.0


def test_clear_sky_irradiance():
    """Meinel's model gives 1353 * 0.7 = 947 W/m2 at air mass 1 (the zenith); Kasten-Young's air
    mass is 1.994 at 30 deg (the plane-parallel 1 / sin 30 = 2, less the Earth's curvature) and
    about 38 at the horizon; no light with the sun below it."""
    zenith = Sun(90.0, 0.0, np.array([0.0, 0.0, 1.0]))
    assert zenith.air_mass == pytest.approx(1.0, abs=1e-3)
    assert zenith.direct_w_m2 == pytest.approx(947.0, abs=1.0)
    assert Sun(30.0, 0.0, np.zeros(3)).air_mass == pytest.approx(1.994, abs=0.005)
    assert Sun(0.0, 0.0, np.zeros(3)).air_mass == pytest.approx(38.0, abs=0.2)
    below = Sun(-1.0, 0.0, np.zeros(3))
    assert below.direct_w_m2 == 0.0 and below.diffuse_w_m2 == 0.0
    assert 0.06 < zenith.diffuse_w_m2 / zenith.direct_w_m2 < 0.14  # ASHRAE's clear-sky range
