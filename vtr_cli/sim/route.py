"""The designed route of a scenario: piecewise-constant curvature from the pose (0, 0, 0)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Route:
    """The route sampled every ``step_m`` metres: distance, position, heading and curvature."""

    distance_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    curvature_per_m: np.ndarray

    @property
    def length_m(self) -> float:
        return float(self.distance_m[-1])


def build_route(segments: tuple[tuple[float, float], ...], step_m: float = 0.05) -> Route:
    """Integrate constant-curvature segments exactly, sampled every ``step_m`` (and at each end)."""
    s_all, x_all, y_all, yaw_all, k_all = [0.0], [0.0], [0.0], [0.0], [segments[0][1]]
    s0 = x0 = y0 = yaw0 = 0.0
    for length, kappa in segments:
        n = max(1, math.ceil(length / step_m))
        for j in range(1, n + 1):
            u = length * j / n
            if kappa == 0.0:
                x = x0 + u * math.cos(yaw0)
                y = y0 + u * math.sin(yaw0)
            else:
                x = x0 + (math.sin(yaw0 + kappa * u) - math.sin(yaw0)) / kappa
                y = y0 - (math.cos(yaw0 + kappa * u) - math.cos(yaw0)) / kappa
            s_all.append(s0 + u)
            x_all.append(x)
            y_all.append(y)
            yaw_all.append(yaw0 + kappa * u)
            k_all.append(kappa)
        s0, x0, y0, yaw0 = s_all[-1], x_all[-1], y_all[-1], yaw_all[-1]
    return Route(
        np.array(s_all), np.array(x_all), np.array(y_all), np.array(yaw_all), np.array(k_all)
    )
