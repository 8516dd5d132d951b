"""The sun over the simulated world: its direction and the daylight it gives, from latitude, day
of year and solar time.

Position: the solar declination by the cosine approximation (Spencer's and Cooper's formulas
agree with it within 0.5 deg), ``delta = -23.44 deg * cos(360 deg / 365 * (day + 10))``; the hour
angle ``H = 15 deg * (t - 12)`` of solar time t (hours, noon when the sun crosses the meridian);
the elevation from ``sin(el) = sin(lat) sin(delta) + cos(lat) cos(delta) cos(H)``. Sunrise and
sunset are where the sun's centre crosses the geometric horizon, ``cos(H0) = -tan(lat)
tan(delta)`` (no refraction: they fall about 4 minutes inside the almanac's).

Daylight on a clear day (the world's light model): the direct normal irradiance by Meinel and
Meinel (1976), ``DNI = 1353 W/m2 * 0.7 ** (AM ** 0.678)``, the air mass AM by Kasten and Young
(1989), and the sky's diffuse irradiance on a horizontal surface a fixed fraction of it
(ASHRAE's clear-sky factor C, 0.06-0.14 over the year), so both fall towards dusk.

Directions are in the world frame of REP 103: x east, y north, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

OBLIQUITY_DEG = 23.44  # the Earth's axial tilt: the declination's amplitude
SOLAR_CONSTANT_W_M2 = 1353.0  # Meinel and Meinel's extraterrestrial irradiance
SKY_DIFFUSE_FACTOR = 0.12  # ASHRAE clear-sky C in summer: diffuse horizontal / DNI


def declination_deg(day_of_year: float) -> float:
    """Solar declination (deg) on ``day_of_year`` (1 = 1 January)."""
    return -OBLIQUITY_DEG * math.cos(math.radians(360.0 / 365.0 * (day_of_year + 10.0)))


def daylight_hours(latitude_deg: float, day_of_year: float) -> tuple[float, float]:
    """(sunrise, sunset) in solar hours; (0, 24) in polar day, (12, 12) in polar night."""
    phi, delta = math.radians(latitude_deg), math.radians(declination_deg(day_of_year))
    cos_h0 = -math.tan(phi) * math.tan(delta) if abs(latitude_deg) < 90.0 else \
        -math.copysign(math.inf, latitude_deg * delta)
    if cos_h0 <= -1.0:
        return 0.0, 24.0
    if cos_h0 >= 1.0:
        return 12.0, 12.0
    half_day_h = math.degrees(math.acos(cos_h0)) / 15.0
    return 12.0 - half_day_h, 12.0 + half_day_h


@dataclass(frozen=True)
class Sun:
    """The sun at one instant: elevation and azimuth (deg; azimuth from north, clockwise) and
    the unit vector towards it in the world frame (x east, y north, z up)."""

    elevation_deg: float
    azimuth_deg: float
    direction: np.ndarray

    @property
    def air_mass(self) -> float:
        """Kasten-Young relative air mass (1 at the zenith, about 38 at the horizon)."""
        el = max(self.elevation_deg, 0.0)
        return 1.0 / (math.sin(math.radians(el)) + 0.50572 * (el + 6.07995) ** -1.6364)

    @property
    def direct_w_m2(self) -> float:
        """Direct normal irradiance on a clear day (W/m2); 0 with the sun below the horizon."""
        if self.elevation_deg <= 0.0:
            return 0.0
        return SOLAR_CONSTANT_W_M2 * 0.7 ** (self.air_mass ** 0.678)

    @property
    def diffuse_w_m2(self) -> float:
        """The sky's diffuse irradiance on a horizontal surface (W/m2)."""
        return SKY_DIFFUSE_FACTOR * self.direct_w_m2


def sun_at(latitude_deg: float, day_of_year: float, solar_time_h: float) -> Sun:
    """The sun at ``solar_time_h`` (hours) on ``day_of_year`` at ``latitude_deg`` (+ north)."""
    phi = math.radians(latitude_deg)
    delta = math.radians(declination_deg(day_of_year))
    h = math.radians(15.0 * (solar_time_h - 12.0))
    east = -math.cos(delta) * math.sin(h)
    north = math.sin(delta) * math.cos(phi) - math.cos(delta) * math.cos(h) * math.sin(phi)
    up = math.sin(phi) * math.sin(delta) + math.cos(phi) * math.cos(delta) * math.cos(h)
    d = np.array([east, north, up])
    d /= np.linalg.norm(d)
    return Sun(math.degrees(math.asin(float(np.clip(d[2], -1.0, 1.0)))),
               math.degrees(math.atan2(east, north)) % 360.0, d)
