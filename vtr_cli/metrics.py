"""Figures of one trial from its step table: maximum and RMS errors, over the whole trial and past
the initial-condition blend (the start offset bounds the whole-trial maximum from below)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd


def _max_abs(values: np.ndarray) -> float:
    """Largest magnitude, ignoring NaN (steps without an estimate: lost)."""
    values = values[np.isfinite(values)]
    return float(np.max(np.abs(values))) if values.size else math.nan


def _rms(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(np.square(values)))) if values.size else math.nan


def error_figures(steps: pd.DataFrame, k_ic: int) -> dict[str, float]:
    """Max / RMS lateral (m) and heading (deg) errors, also past the trial's first ``k_ic``
    vertices.

    Steps marked ``intervention`` count: the error that made the operator intervene is the
    largest of the trial. With simulator truth in the table (``true_*`` columns) the true
    figures are given beside the estimated ones.
    """
    lat = steps["lateral_error_m"].to_numpy(dtype=float)
    head = np.degrees(steps["heading_error_rad"].to_numpy(dtype=float))
    vertex = steps["vertex"].to_numpy()
    # the blend is counted from the trial's first measured vertex (a log may start mid-route)
    measured = np.flatnonzero(np.isfinite(lat))
    past = vertex >= (vertex[measured[0]] if measured.size else 0) + k_ic
    out = {
        "max_lateral_error_m": _max_abs(lat),
        "rms_lateral_error_m": _rms(lat),
        "max_heading_error_deg": _max_abs(head),
        "rms_heading_error_deg": _rms(head),
        "max_lateral_error_after_ic_m": _max_abs(lat[past]),
        "rms_lateral_error_after_ic_m": _rms(lat[past]),
        "max_heading_error_after_ic_deg": _max_abs(head[past]),
    }
    if "true_lateral_error_m" in steps:
        true_lat = steps["true_lateral_error_m"].to_numpy(dtype=float)
        true_head = np.degrees(steps["true_heading_error_rad"].to_numpy(dtype=float))
        diff = np.abs(lat - true_lat)
        diff = diff[np.isfinite(diff)]
        dh = np.abs(head - true_head)
        dh = dh[np.isfinite(dh)]
        out |= {
            "true_max_lateral_error_m": _max_abs(true_lat),
            "true_max_heading_error_deg": _max_abs(true_head),
            "localization_error_p50_m": float(np.percentile(diff, 50)) if diff.size else math.nan,
            "localization_error_p99_m": float(np.percentile(diff, 99)) if diff.size else math.nan,
            "localization_heading_error_p50_deg":
                float(np.percentile(dh, 50)) if dh.size else math.nan,
            "localization_heading_error_p99_deg":
                float(np.percentile(dh, 99)) if dh.size else math.nan,
        }
    return out
