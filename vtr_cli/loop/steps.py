"""One row of a trial's step table (``trials/NNNN/steps``, docs/FORMAT.md), typed: the
simulator writes one per control step, a log repeat one per frame. Each producer fills the
fields its table has; ``step_table`` keeps that table's columns in their documented order."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from vtr_cli.store.experiences import NOT_RELOCALIZED

NAN = math.nan


@dataclass(frozen=True)
class StepRow:
    """Errors (m, rad) to ``vertex``, speeds (m/s) and yaw rates (rad/s) of one step."""

    step: int
    time_s: float
    vertex: int
    distance_m: float
    status: str
    longitudinal_error_m: float = NAN
    lateral_error_m: float = NAN
    heading_error_rad: float = NAN
    speed_mps: float = NAN
    omega_fb_radps: float = NAN
    omega_ff_radps: float = NAN
    omega_cmd_radps: float = NAN
    ilc_lateral_error_m: float = NAN
    ilc_heading_error_rad: float = NAN
    inliers: int = 0
    experience_id: int = NOT_RELOCALIZED  # the keyframe that localized it (-1: the teach one)
    # the simulator: the commanded speed and the truth
    speed_cmd_mps: float = NAN
    true_x_m: float = NAN
    true_y_m: float = NAN
    true_yaw_rad: float = NAN
    true_lateral_error_m: float = NAN
    true_heading_error_rad: float = NAN
    # a log: the frame's stamp and what the robot was told (its /cmd_vel)
    stamp_ns: int = 0
    logged_speed_cmd_mps: float = NAN
    logged_omega_cmd_radps: float = NAN


_CORE = ("step", "time_s")
_ERRORS = ("vertex", "distance_m", "longitudinal_error_m", "lateral_error_m",
           "heading_error_rad", "speed_mps", "omega_fb_radps", "omega_ff_radps",
           "omega_cmd_radps", "status", "ilc_lateral_error_m", "ilc_heading_error_rad")
SIM_COLUMNS = (*_CORE, *_ERRORS, "speed_cmd_mps", "true_x_m", "true_y_m", "true_yaw_rad",
               "true_lateral_error_m", "true_heading_error_rad", "inliers", "experience_id")
LOG_COLUMNS = (*_CORE, "stamp_ns", *_ERRORS, "inliers", "experience_id", "logged_speed_cmd_mps",
               "logged_omega_cmd_radps")


def step_table(rows: list[StepRow], columns: tuple[str, ...]) -> pd.DataFrame:
    """The step table of ``rows`` with ``columns`` (``SIM_COLUMNS`` or ``LOG_COLUMNS``)."""
    return pd.DataFrame([[getattr(r, c) for c in columns] for r in rows], columns=list(columns))
