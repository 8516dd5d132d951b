"""Spatially indexed P-type iterative learning control (paper section IV-B, eqs. 2 and 3).

The feedforward is one yaw rate per path vertex. After trial j, each vertex's error is the mean
of the errors of the control steps at which that vertex was the nearest (``vertex_errors``); the
update of eq. (2) then uses the lookahead average of those errors over vertices i+2 .. i+m.
Near the route's end that window is cut to the vertices that exist (at least the last one), so
the last vertices' feedforward settles too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vtr_cli.control.feedback import MIN_COS_HEADING
from vtr_cli.params import IlcParams


def vertex_errors(
    step_vertex: np.ndarray, step_values: np.ndarray, n_vertices: int
) -> np.ndarray:
    """Mean of ``step_values`` per vertex (NaN where no step was nearest to that vertex).

    Vertices skipped between two visited ones (a fast robot can pass a 0.2 m vertex between two
    control steps) get values interpolated linearly from their visited neighbours; vertices
    passed while localization was lost (NaN steps between them) stay NaN.
    """
    step_vertex = np.asarray(step_vertex, dtype=int)
    values = np.asarray(step_values, dtype=float)
    ok = np.isfinite(values)
    sums = np.bincount(step_vertex[ok], weights=values[ok], minlength=n_vertices)
    counts = np.bincount(step_vertex[ok], minlength=n_vertices)
    out = np.full(n_vertices, np.nan)
    seen = counts > 0
    out[seen] = sums[seen] / counts[seen]
    idx = np.flatnonzero(seen)
    if idx.size >= 2:
        inside = np.arange(idx[0], idx[-1] + 1)
        gaps = inside[~seen[inside]]
        out[gaps] = np.interp(gaps, idx, out[idx])
    out[passed_while_lost(step_vertex, values, n_vertices)] = np.nan
    return out


def passed_while_lost(
    step_vertex: np.ndarray, step_values: np.ndarray, n_vertices: int
) -> np.ndarray:
    """Mask of the vertices passed during a run of NaN steps (lost): those strictly between
    the vertices of the measured steps before and after the run. They must not learn."""
    step_vertex = np.asarray(step_vertex, dtype=int)
    measured = np.flatnonzero(np.isfinite(np.asarray(step_values, dtype=float)))
    run = np.flatnonzero(np.diff(measured) > 1)  # measured[run] and [run + 1] bracket a run
    va, vb = step_vertex[measured[run]], step_vertex[measured[run + 1]]
    lo, hi = np.minimum(va, vb) + 1, np.maximum(va, vb)
    keep = lo < hi
    edges = np.zeros(n_vertices + 1, dtype=int)  # +1 where a range opens, -1 where it closes
    np.add.at(edges, lo[keep], 1)
    np.add.at(edges, hi[keep], -1)
    return np.cumsum(edges[:-1]) > 0


def lookahead_windows(n: int, lookahead: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last vertex (inclusive) of each vertex's eq. (2) window i+2 .. i+m (``m``
    one for all or per vertex), clipped to the last vertex (the last vertex alone when i+2 is
    past it)."""
    i = np.arange(n)
    return np.minimum(i + 2, n - 1), np.minimum(i + lookahead, n - 1)


@dataclass(frozen=True)
class Eq2Gains:
    """Eq. (2)'s gains: per vertex ``gamma_l`` (rad/s per m) and the lookahead ``m``
    (vertices); ``gamma_h`` (rad/s), which the speed does not change, one for all."""

    gamma_l: np.ndarray
    gamma_h: float
    lookahead: np.ndarray


def eq2_gains(speed_mps: np.ndarray | None, n: int, params: IlcParams) -> Eq2Gains:
    """Eq. (2)'s gains at each vertex's speed: the paper's law kept the same in time.

    In steady state the feedback holds a feedforward error ``d`` (rad/s) at a lateral error
    ``v d / gamma1``, so eq. (2)'s lateral term changes the feedforward by
    ``gamma_l v / gamma1`` of the error per trial: 0.7 with the defaults at 0.35 m/s, 2.0 at
    1.0 m/s, where every trial overshoots by as much as it corrects and the P law never
    settles. And the robot's delay and lag are times, which at 1.0 m/s span three times the
    vertices they span at 0.35 m/s. So at a vertex driven at ``v`` faster than
    ``gain_speed_mps`` (the speed the gains are given at) ``gamma_l`` is divided and the
    lookahead (vertices, rounded) multiplied by ``v / gain_speed_mps``; ``gamma_h`` acts on
    ``sin eH``, i.e. the lateral error's rate per second over the speed, and stays. Slower,
    unknown (NaN) speeds or ``gain_speed_mps = 0``: the gains as given.
    """
    ratio = np.ones(n)
    if speed_mps is not None and params.gain_speed_mps > 0:
        v = np.asarray(speed_mps, dtype=float)
        with np.errstate(invalid="ignore"):
            ratio = np.where(np.isfinite(v), np.maximum(v / params.gain_speed_mps, 1.0), 1.0)
    lookahead = np.maximum(np.rint(params.lookahead * ratio), params.lookahead).astype(int)
    return Eq2Gains(params.gamma_l / ratio, params.gamma_h, lookahead)


def eq2_cos(heading_mean_rad: np.ndarray) -> np.ndarray:
    """The ``cos eH_i`` eq. (2) divides by: of the lookahead mean heading error, clipped at
    the feedback law's ``MIN_COS_HEADING`` (the law is singular at 90 deg)."""
    return np.maximum(np.cos(heading_mean_rad), MIN_COS_HEADING)


def lookahead_average(errors: np.ndarray, lookahead: int | np.ndarray) -> np.ndarray:
    """For each vertex i, the mean of ``errors`` over vertices i+2 .. i+m that exist (eq. 2).

    The window is clipped to the last vertex and, when i+2 is already past it, is the last vertex
    alone. NaN entries (unvisited vertices) are left out; a window with none gives NaN.
    """
    e = np.asarray(errors, dtype=float)
    lo, hi = lookahead_windows(e.size, lookahead)
    ok = np.isfinite(e)
    csum = np.concatenate(([0.0], np.cumsum(np.where(ok, e, 0.0))))
    ccount = np.concatenate(([0], np.cumsum(ok)))
    total = csum[hi + 1] - csum[lo]
    count = ccount[hi + 1] - ccount[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def p_update(
    omega_ff_radps: np.ndarray,
    lateral_error_m: np.ndarray,
    heading_error_rad: np.ndarray,
    params: IlcParams,
    speed_mps: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. (2): next trial's feedforward from this trial's and its per-vertex errors.

    ``omega_next[i] = gamma_u omega[i] + (-gamma_L eL_i - gamma_H sin eH_i) / cos eH_i`` with the
    lookahead errors eL_i, eH_i, and the gains at the vertices' ``speed_mps`` (``eq2_gains``;
    None: as given). Vertices whose lookahead window holds no measured error (never
    reached, or localization lost there) keep their previous feedforward unchanged. The result is
    bounded to +-``max_ff_dps``.
    """
    omega = np.asarray(omega_ff_radps, dtype=float)
    gains = eq2_gains(speed_mps, omega.size, params)
    e_l = lookahead_average(lateral_error_m, gains.lookahead)
    e_h = lookahead_average(heading_error_rad, gains.lookahead)
    known = np.isfinite(e_l) & np.isfinite(e_h)
    cos_h = eq2_cos(np.where(known, e_h, 0.0))
    correction = (-gains.gamma_l * np.where(known, e_l, 0.0)
                  - gains.gamma_h * np.sin(np.where(known, e_h, 0.0))) / cos_h
    return bound_feedforward(np.where(known, params.gamma_u * omega + correction, omega), params)


def growing_vertices(history_m: list[np.ndarray], tolerance_m: float) -> np.ndarray:
    """Mask of the vertices whose error magnitude grew by more than ``tolerance_m`` in each of
    the last two trials (``history_m``: per-vertex errors, oldest first, at least three)."""
    n = history_m[-1].size
    if len(history_m) < 3 or tolerance_m <= 0:
        return np.zeros(n, dtype=bool)
    a, b, c = (np.abs(np.asarray(h, dtype=float)) for h in history_m[-3:])
    with np.errstate(invalid="ignore"):
        return (b > a + tolerance_m) & (c > b + tolerance_m)


def initial_condition_weight(vertex: int, k_ic: int) -> float:
    """Eq. (3): weight (k_ic - i) / k_ic of the start error in the desired state at vertex i.

    The desired state over the first ``k_ic`` vertices is ``w * z_start`` (z_d = 0 otherwise), so
    a trial that starts off the path is led back smoothly and its start error is not learned.
    """
    if k_ic <= 0 or vertex >= k_ic:
        return 0.0
    return (k_ic - max(vertex, 0)) / k_ic


def blend_approach_rad(start_lateral_m: float, blend_length_m: float) -> float:
    """The angle (rad) of the eq. (3) blend's path back to the route: the start lateral error
    over the blend's length (0 for a blend of no length)."""
    return math.atan2(start_lateral_m, blend_length_m) if blend_length_m > 0 else 0.0


def blend_reference(vertex_from_start: int, start_lateral_m: float, start_heading_rad: float,
                    approach_rad: float, k_ic: int) -> tuple[float, float]:
    """Eq. (3)'s desired lateral (m) and heading (rad) errors ``vertex_from_start`` vertices
    into a trial that started at those errors: the start lateral error fades out over
    ``k_ic`` vertices, and the desired heading is that of the fading path itself (the start
    heading fading, minus the approach angle towards the route) while it lasts."""
    w = initial_condition_weight(vertex_from_start, k_ic)
    return w * start_lateral_m, w * start_heading_rad - (approach_rad if w > 0 else 0.0)


def learning_ramp(vertices: np.ndarray, start_vertex: int, params: IlcParams) -> np.ndarray:
    """The learning weight ``1 - w_i`` of ``vertices`` in a trial that started at
    ``start_vertex``: the complement of the eq. (3) weight with ``ic_learning_ramp``, else 1
    everywhere."""
    i = np.asarray(vertices)
    if not params.ic_learning_ramp or params.k_ic <= 0:
        return np.ones(i.size)
    return np.clip((i - start_vertex) / params.k_ic, 0.0, 1.0)


def start_vertex(step_vertex: np.ndarray, step_values: np.ndarray) -> int:
    """The vertex a trial started at: that of its first measured step (a log may start
    anywhere on the route, and its first frames may be lost). 0 when none is measured."""
    ok = np.flatnonzero(np.isfinite(np.asarray(step_values, dtype=float)))
    return int(np.asarray(step_vertex)[ok[0]]) if ok.size else 0


def bound_feedforward(omega_ff_radps, params: IlcParams):
    """The feedforward clipped to +-``max_ff_dps`` (float or array)."""
    bound = math.radians(params.max_ff_dps)
    return np.clip(omega_ff_radps, -bound, bound)


def learn(
    omega_ff_radps: np.ndarray,
    lateral_error_m: np.ndarray,
    heading_error_rad: np.ndarray,
    params: IlcParams,
    keep: np.ndarray | None = None,
    start_vertex: int = 0,
    speed_mps: np.ndarray | None = None,
) -> np.ndarray:
    """One trial-to-trial update: eq. (2), faded in over the initial-condition blend of eq. (3).

    Inside the first ``k_ic`` vertices the errors are dominated by this trial's own start offset,
    which the next trial does not repeat (its sign and size are random): the plant cannot follow
    the blended desired state exactly, and what it leaves over would be learned as if it were a
    repeating disturbance. With ``ic_learning_ramp`` on (the default) the eq. (2) change at vertex
    i is therefore weighted by ``1 - w_i``, the complement of the eq. (3) weight: no learning at
    the trial's ``start_vertex``, full learning ``k_ic`` vertices on. Off, eq. (2) applies
    unweighted. Vertices in the mask ``keep`` (passed while lost) keep their feedforward. The
    result is bounded to +-``max_ff_dps`` everywhere, kept vertices too. ``speed_mps``: the
    speed driven at each vertex, for eq. (2)'s gains (``eq2_gains``).
    """
    updated = p_update(omega_ff_radps, lateral_error_m, heading_error_rad, params, speed_mps)
    previous = np.asarray(omega_ff_radps, dtype=float)
    ramp = learning_ramp(np.arange(previous.size), start_vertex, params)
    updated = previous + ramp * (updated - previous)
    if keep is not None:
        updated = np.where(keep, previous, updated)
    return bound_feedforward(updated, params)
