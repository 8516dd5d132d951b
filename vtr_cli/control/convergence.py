"""Convergence of the trial-to-trial learning (paper section IV-B), checked before an update.

The paper lifts the closed loop over the route: ``z = z0 + B omega`` with ``z = (eL, v sin eH)``
at every vertex and ``B`` block lower-triangular, and the update of eq. (2),
``omega' = gamma_u omega + Gamma e`` with ``e = -z`` (``Gamma``: the lookahead average of
``gamma_L eL + gamma_H sin eH`` over vertices i+2 .. i+m, divided by cos eH_i, weighted by the
eq. 3 ramp). Its error map ``gamma_u I - B Gamma`` (2K x 2K) has K eigenvalues fixed at
``gamma_u`` (the part of the error no feedforward moves); the others are those of the
feedforward map ``M = gamma_u I - Gamma B`` (K x K), whose spectral radius (below 1: learning
converges) and largest singular value (below 1: the change shrinks every trial, monotonically)
are reported.

``B`` is linearized about the last trial (its speed and heading at each vertex). The paper's
vertex-step model has no actuator dynamics, and with it the lookahead law looks unstable (the
lookahead exists to reach past the robot's lag); the model here adds a ``PlantModel`` (delay,
first-order lag, gain; the scenario's robot in the simulator) and is stepped at the control
rate, so the check predicts what the robot does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vtr_cli.control.ilc import learning_ramp
from vtr_cli.params import ControllerParams, IlcParams

WINDOW = 400  # vertices per dense block; longer routes are checked in overlapping windows
MAX_WINDOWS = 16  # spread evenly over very long routes
MIN_SPEED_MPS = 0.05
# a spectral radius within this of 1 is "marginal": the model's own error is of that order, and
# the paper's default gains with gamma_u = 1 sit there (slow growth of some modes is possible)
MARGIN = 0.05


@dataclass(frozen=True)
class ConvergenceCheck:
    """The figures of the linearized trial-to-trial map of an update."""

    spectral_radius: float
    max_singular_value: float
    vertices: int
    windows: int

    @property
    def converges(self) -> bool:
        return self.spectral_radius < 1.0

    @property
    def diverges(self) -> bool:
        """Clearly above 1: the update would not converge (warned; refused with --safe)."""
        return self.spectral_radius >= 1.0 + MARGIN

    @property
    def monotonic(self) -> bool:
        return self.max_singular_value < 1.0

    def to_dict(self) -> dict:
        return {"convergence_spectral_radius": self.spectral_radius,
                "convergence_max_singular_value": self.max_singular_value,
                "convergence_converges": self.converges,
                "convergence_monotonic": self.monotonic,
                "convergence_diverges": self.diverges,
                "convergence_windows": self.windows}


@dataclass(frozen=True)
class PlantModel:
    """What the check assumes of the robot's yaw-rate response to a command: a pure delay, a
    first-order lag and a gain ``yaw_gain / (1 + understeer v^2)`` at speed v (the paper's
    model is 0, 0, 1, 0), at the control rate."""

    control_rate_hz: float = 10.0
    delay_s: float = 0.0
    lag_s: float = 0.0
    yaw_gain: float = 1.0
    understeer: float = 0.0  # s^2/m^2

    def gain(self, speed_mps):
        """The turning efficiency at ``speed_mps`` (float or array)."""
        return self.yaw_gain / (1.0 + self.understeer * speed_mps ** 2)


BAND_VERTICES = 40  # impulse responses are followed this many vertices (they die out well before)


def lifted_band(spacing_m: np.ndarray, speed_mps: np.ndarray, heading_rad: np.ndarray,
                controller: ControllerParams, plant: PlantModel | None = None,
                length: int = BAND_VERTICES) -> np.ndarray:
    """The lifted ``B`` as a band (K x length x 2): ``band[c, j]`` is z at vertex c + j (0 past
    the route's end), averaged over the control steps at that vertex (as the ILC measures it),
    for a unit feedforward held at vertex c. Responses are cut off after ``length`` vertices
    (they have died out long before), so the cost is linear in K.

    The closed loop is simulated in control steps, linearized about the trial (its speed and
    heading at each vertex): ``eL' = v eH``, ``eH' = r``, the yaw rate ``r`` following the
    plant's gain at that speed times the delayed command through the lag, the command being
    eq. (1)'s feedback plus the feedforward. All K responses step in lockstep through time from
    their own vertex's start, each with the speed and heading of the vertex it has reached.
    """
    plant = plant or PlantModel()
    k = spacing_m.size
    dt = 1.0 / plant.control_rate_hz
    steps = np.maximum(np.rint(spacing_m / (speed_mps * dt)), 1).astype(int)
    ends = np.cumsum(steps)  # global control step at which each vertex ends
    horizon = int(np.max(ends[np.minimum(np.arange(k) + length, k) - 1] - (ends - steps)))
    nd = int(round(plant.delay_s / dt))
    a = math.exp(-dt / plant.lag_s) if plant.lag_s > 0 else 0.0
    g1, g2 = controller.gamma1, controller.gamma2
    cos_h = np.cos(heading_rad)
    gain = plant.gain(speed_mps)
    e_l, e_h, r = np.zeros(k), np.zeros(k), np.zeros(k)
    queue = [np.zeros(k) for _ in range(nd)]
    own = np.arange(k)
    vi = own.copy()  # the vertex each response has reached
    into = np.zeros(k, dtype=int)  # control steps spent at it so far
    live = np.ones(k, dtype=bool)  # not yet past vertex c + length - 1 or the route's end
    # per response, the sums of z at vertices c .. c + length - 1, and a last slot that takes
    # what a response adds once it is no longer live (each response is at one vertex per step,
    # so plain fancy-index accumulation is exact)
    width = length + 1
    sum_l, sum_h = np.zeros(k * width), np.zeros(k * width)
    base = own * width
    for _ in range(horizon):
        v = speed_mps[vi]
        queue.append((-g1 * e_l - g2 * v * e_h) / (v * cos_h[vi]) + (vi == own))
        r = a * r + (1.0 - a) * gain[vi] * queue.pop(0)
        e_l = e_l + dt * v * e_h
        e_h = e_h + dt * r
        slot = base + np.where(live, vi - own, length)
        sum_l[slot] += e_l
        sum_h[slot] += v * e_h
        into += 1
        done = into >= steps[vi]
        into[done] = 0
        live &= ~(done & ((vi == k - 1) | (vi - own == length - 1)))
        vi = np.minimum(vi + done, k - 1)
    # the mean over the control steps at vertex c + j (0 past the route's end)
    idx = own[:, None] + np.arange(length)[None, :]
    n = steps[np.minimum(idx, k - 1)]
    sums = np.stack([sum_l.reshape(k, width)[:, :length], sum_h.reshape(k, width)[:, :length]],
                    axis=2)
    band = sums / n[:, :, None]
    band[idx >= k] = 0.0
    return band


def band_to_dense(band: np.ndarray, lo: int = 0, hi: int | None = None) -> np.ndarray:
    """The dense lifted ``B`` (2n x n) of vertices lo .. hi-1 from a band."""
    k, length, _ = band.shape
    hi = k if hi is None else hi
    n = hi - lo
    c = np.arange(n)[:, None]
    j = np.arange(length)[None, :]
    ok = c + j < n
    rows = 2 * (c + j)[ok]
    cols = np.broadcast_to(c, ok.shape)[ok]
    part = band[lo:hi][ok]
    B = np.zeros((2 * n, n))
    B[rows, cols] = part[:, 0]
    B[rows + 1, cols] = part[:, 1]
    return B


def learning_gain(speed_mps: np.ndarray, heading_rad: np.ndarray, params: IlcParams,
                  first_vertex: int = 0) -> np.ndarray:
    """``Gamma`` (K x 2K) of eq. (2) acting on ``e = -z``, with the end-clipped lookahead
    window and the eq. (3) learning ramp of the first ``k_ic`` vertices."""
    k = speed_mps.size
    ramp = learning_ramp(k, first_vertex, params)
    G = np.zeros((k, 2 * k))
    for i in range(k):
        lo, hi = min(i + 2, k - 1), min(i + params.lookahead, k - 1)
        window = np.arange(lo, hi + 1)
        scale = ramp[i] / (window.size * max(math.cos(heading_rad[i]), 0.2))
        G[i, 2 * window] = params.gamma_l * scale
        G[i, 2 * window + 1] = params.gamma_h * scale / speed_mps[window]
    return G


def linearization(distance_m: np.ndarray, speed_mps: np.ndarray, heading_rad: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-vertex spacing, speed and heading to linearize about; NaN (not reached) vertices take
    the median speed and zero heading."""
    n = distance_m.size
    v = np.asarray(speed_mps, dtype=float)
    h = np.asarray(heading_rad, dtype=float)
    fill = np.nanmedian(v) if np.any(np.isfinite(v)) else 0.35
    v = np.maximum(np.where(np.isfinite(v), v, fill), MIN_SPEED_MPS)
    h = np.where(np.isfinite(h), h, 0.0)
    last = distance_m[-1] - distance_m[-2] if n > 1 else 0.2
    ds = np.maximum(np.diff(distance_m, append=distance_m[-1] + last), 1e-3)
    return ds, v, h


def check_update(distance_m: np.ndarray, speed_mps: np.ndarray, heading_rad: np.ndarray,
                 controller: ControllerParams, params: IlcParams,
                 plant: PlantModel | None = None, band: np.ndarray | None = None
                 ) -> ConvergenceCheck:
    """Spectral radius and largest singular value of the law's trial-to-trial map about a trial.

    ``speed_mps`` and ``heading_rad`` are the trial's per-vertex speed and heading error (NaN:
    not reached). The map of the feedforward is, for the law ``params.law``:
    p: ``gamma_u I - Gamma B``; q-filtered: ``F (gamma_u I - Gamma B)`` with ``F`` the filter;
    norm-optimal: ``I - W K (B' Q B + R)`` with ``K = (B' Q B + R + S)^-1`` and ``W`` the
    eq. (3) ramp. Routes longer than ``WINDOW`` vertices are checked in windows overlapping by
    half, and the worst window is reported: the lifted matrices' entries decay with distance,
    so the windows see what the whole would (at most ``MAX_WINDOWS``, spread over the route).
    """
    from vtr_cli.control.laws import gaussian_filter_matrix

    n = distance_m.size
    ds, v, h = linearization(distance_m, speed_mps, heading_rad)
    if band is None:
        band = lifted_band(ds, v, h, controller, plant)
    starts = [0] if n <= WINDOW else list(range(0, n - WINDOW, WINDOW // 2)) + [n - WINDOW]
    if len(starts) > MAX_WINDOWS:
        starts = [starts[i] for i in np.linspace(0, len(starts) - 1, MAX_WINDOWS).astype(int)]
    rho = sigma = 0.0
    for s in starts:
        e = min(s + WINDOW, n)
        B = band_to_dense(band, s, e)
        ramp = learning_ramp(e - s, s, params)
        if params.law == "norm-optimal":
            q = np.tile([params.no_q_lateral, params.no_q_heading], e - s)
            BQB = B.T @ (q[:, None] * B)
            R = params.no_r * np.eye(e - s)
            K = np.linalg.inv(BQB + R + params.no_s * np.eye(e - s))
            M = np.eye(e - s) - ramp[:, None] * (K @ (BQB + R))
        else:
            G = learning_gain(v[s:e], h[s:e], params, s)
            M = params.gamma_u * np.eye(e - s) - G @ B
            if params.law == "q-filtered":
                M = gaussian_filter_matrix(distance_m[s:e], params.q_cutoff_cpm) @ M
        # vertices that never learn (the start of the eq. 3 ramp) keep their feedforward: an
        # eigenvalue of exactly 1 that says nothing about convergence
        active = ramp > 0
        M = M[np.ix_(active, active)]
        rho = max(rho, float(np.max(np.abs(np.linalg.eigvals(M)))))
        sigma = max(sigma, float(np.linalg.norm(M, 2)))
    return ConvergenceCheck(rho, sigma, n, len(starts))
