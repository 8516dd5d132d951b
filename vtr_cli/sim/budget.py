"""The ground texture's grid of a simulated run, for its memory estimate
(:mod:`vtr_cli.budget`, which the estimate and its bounds live in, shared with repeats on a
log) and for the camera that renders it."""

from __future__ import annotations

import math

import numpy as np


def ground_grid(x_m: np.ndarray, y_m: np.ndarray, ground_range_m: float, ground_res_m: float
                ) -> tuple[float, float, int, int]:
    """The ground texture's grid over a route's points: (x0, y0) of its corner (m) and its
    width and height in cells, ``ground_range_m`` + 2 m around the route's extent."""
    margin = ground_range_m + 2.0
    x0 = float(np.min(x_m) - margin)
    y0 = float(np.min(y_m) - margin)
    w = int(math.ceil((float(np.max(x_m)) + margin - x0) / ground_res_m))
    h = int(math.ceil((float(np.max(y_m)) + margin - y0) / ground_res_m))
    return x0, y0, w, h
