"""The feedback-linearized path-tracking law of the paper (section IV-A, Samson 1991).

With ``z1 = lateral_error_m`` and ``z2 = v sin(heading_error)``, choosing
``eta = -gamma1 z1 - gamma2 z2`` gives the stable closed loop of eq. (1); solving for the yaw rate:
``omega_fb = (-gamma1 eL - gamma2 v sin eH) / (v cos eH)``.
"""

from __future__ import annotations

import math

import numpy as np

MIN_SPEED_MPS = 0.05  # below this the law's 1/v is clipped: a robot at rest is not steered hard
MIN_COS_HEADING = 0.2  # the law is singular at |eH| = 90 deg; clip its cosine there


def feedback_yaw_rate(
    lateral_error_m: float, heading_error_rad: float, speed_mps: float, gamma1: float, gamma2: float
) -> float:
    """Yaw-rate command omega_fb (rad/s) that steers the errors to zero (paper section IV-A)."""
    v = max(speed_mps, MIN_SPEED_MPS)
    cos_h = max(math.cos(heading_error_rad), MIN_COS_HEADING)
    return (-gamma1 * lateral_error_m - gamma2 * v * math.sin(heading_error_rad)) / (v * cos_h)


def closed_loop_matrix(dt_s: float, gamma1: float, gamma2: float) -> np.ndarray:
    """State matrix of eq. (1): z[k+1] = A z[k] for the linearized error dynamics."""
    return np.array([[1.0, dt_s], [-dt_s * gamma1, 1.0 - dt_s * gamma2]])


def is_stable(dt_s: float, gamma1: float, gamma2: float) -> bool:
    """True when both eigenvalues of eq. (1) lie strictly inside the unit circle.

    Positive gains are stable in continuous time. Sampled at ``dt_s`` (Jury's test on
    ``l^2 - (2 - dt g2) l + (1 - dt g2 + dt^2 g1)``) they also need ``dt g1 < g2`` and
    ``2 dt g2 < 4 + dt^2 g1``: true for the gains used here at 10 Hz.
    """
    return bool(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(dt_s, gamma1, gamma2)))) < 1.0)
