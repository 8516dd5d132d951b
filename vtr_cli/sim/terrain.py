"""Terrain zones as places in the world: corridors around the designed route.

A robot meets a zone where it is, not when: its position is projected onto the designed route
(a windowed nearest-sample search, constant cost per call) to get its station along the route and
its offset from it. A zone acts where ``from_m <= station <= to_m`` and ``|offset| <= width_m``,
fading in and out linearly over ``ramp_m`` inside both ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vtr_cli.geometry import NearestVertexTracker, relative_planar
from vtr_cli.sim.route import Route
from vtr_cli.sim.scenario import Zone


@dataclass(frozen=True)
class TerrainEffect:
    """What the ground does to the robot at one place.

    ``yaw_gain`` and ``speed_gain`` multiply the robot's turning efficiency and speed;
    ``downhill_x``/``downhill_y`` is the world-frame horizontal direction the ground falls away
    to, scaled by the sine of the slope angle (zero on level ground).
    """

    yaw_gain: float = 1.0
    speed_gain: float = 1.0
    downhill_x: float = 0.0
    downhill_y: float = 0.0


LEVEL = TerrainEffect()


class Terrain:
    """Looks up the :class:`TerrainEffect` at a world position."""

    def __init__(self, route: Route, zones: tuple[Zone, ...]):
        self._route = route
        self._zones = tuple(z for z in zones if z.kind in ("sand", "side-slope"))
        self._glare = tuple(z for z in zones if z.kind == "glare")
        self._tracker = NearestVertexTracker(route.x_m, route.y_m, behind=10, ahead=40)

    def reset(self) -> None:
        """Start the route search from the route's beginning again (a new pass)."""
        self._tracker.reset(0)

    def _place(self, x_m: float, y_m: float) -> tuple[float, float, float]:
        """Station along the route (m), offset from it (m, + left) and the route's yaw there."""
        r = self._route
        i = self._tracker.update(x_m, y_m)
        yaw = float(r.yaw_rad[i])
        offset = relative_planar((r.x_m[i], r.y_m[i], yaw), (x_m, y_m, yaw))[1]
        return float(r.distance_m[i]), offset, yaw

    def glare(self, x_m: float, y_m: float) -> bool:
        """Whether a glare zone blinds the camera at (x, y)."""
        if not self._glare:
            return False
        station, offset, _ = self._place(x_m, y_m)
        return any(z.from_m <= station <= z.to_m and abs(offset) <= z.width_m
                   for z in self._glare)

    def at(self, x_m: float, y_m: float) -> TerrainEffect:
        """The ground's effect at (x, y) in the world frame."""
        if not self._zones:
            return LEVEL
        station, offset, yaw = self._place(x_m, y_m)
        yaw_gain = speed_gain = 1.0
        dx = dy = 0.0
        for z in self._zones:
            if not (z.from_m <= station <= z.to_m) or abs(offset) > z.width_m:
                continue
            edge = min(station - z.from_m, z.to_m - station)
            w = 1.0 if z.ramp_m == 0.0 else min(edge / z.ramp_m, 1.0)
            if z.kind == "sand":
                yaw_gain *= 1.0 + w * (z.yaw_gain - 1.0)
                speed_gain *= 1.0 + w * (z.speed_gain - 1.0)
            else:  # side-slope: + falls away to the right of the route's direction
                s = w * math.sin(math.radians(z.slope_deg))
                dx += s * math.sin(yaw)
                dy -= s * math.cos(yaw)
        return TerrainEffect(yaw_gain, speed_gain, dx, dy)
