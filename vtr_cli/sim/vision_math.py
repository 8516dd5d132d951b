"""Dead-reckoning of path errors between two relocalizations."""

from __future__ import annotations

import math

from vtr_cli.geometry import PathErrors


def dead_reckon(last: PathErrors, dx_m: float, dy_m: float, dyaw_rad: float) -> PathErrors:
    """Errors after a motion (dx, dy in the robot frame at the last fix, dyaw), in the same
    vertex frame: VO or wheel odometry carries the estimate over a frame that did not
    relocalize."""
    c, s = math.cos(last.heading_error_rad), math.sin(last.heading_error_rad)
    return PathErrors(last.longitudinal_error_m + c * dx_m - s * dy_m,
                      last.lateral_error_m + s * dx_m + c * dy_m,
                      math.remainder(last.heading_error_rad + dyaw_rad, math.tau))
