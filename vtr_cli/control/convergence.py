"""Convergence of the trial-to-trial learning (paper section IV-B), checked before an update.

The paper lifts the closed loop over the route: ``z = z0 + B omega`` with ``z = (eL, v sin eH)``
at every vertex and ``B`` block lower-triangular, and the update of eq. (2),
``omega' = gamma_u omega + Gamma e`` with ``e = -z`` (``Gamma``: the lookahead average of
``gamma_L eL + gamma_H sin eH`` over vertices i+2 .. i+m, divided by the cosine of their mean
heading, weighted by the eq. 3 ramp: the law's own operator, ``ilc``). Its error map
``gamma_u I - B Gamma`` (2K x 2K) has K eigenvalues fixed at ``gamma_u`` (the part of the
error no feedforward moves); the others are those of the feedforward map
``M = gamma_u I - Gamma B`` (K x K), whose spectral radius (below 1: learning converges) and
largest singular value (below 1: the change shrinks every trial, monotonically) are reported.

``B`` is linearized about the last trial (its speed and heading at each vertex). The paper's
vertex-step model has no actuator dynamics, and with it the lookahead law looks unstable (the
lookahead exists to reach past the robot's lag); the model (``lifted``) adds a ``PlantModel``
(delay, first-order lag, gain; the scenario's robot in the simulator) and is stepped at the
control rate, so the check predicts what the robot does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vtr_cli.control.ilc import (
    eq2_cos,
    eq2_gains,
    learning_ramp,
    lookahead_average,
    lookahead_windows,
)
from vtr_cli.control.laws import law_named
from vtr_cli.control.lifted import (
    PlantModel,
    band_to_dense,
    lifted_band,
    linearization,
    one_blas_thread,
)
from vtr_cli.params import ControllerParams, IlcParams

WINDOW = 400  # vertices per dense block; longer routes are checked in overlapping windows
MAX_WINDOWS = 16  # spread evenly over very long routes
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


def learning_gain(speed_mps: np.ndarray, heading_rad: np.ndarray, params: IlcParams,
                  ramp: np.ndarray) -> np.ndarray:
    """``Gamma`` (K x 2K): eq. (2) linearized about the trial (its heading errors), acting on
    ``e = -z``, with the law's own gains at these speeds, lookahead windows and cosine
    (``ilc``) and the eq. (3) learning ``ramp`` of these vertices."""
    k = speed_mps.size
    gains = eq2_gains(speed_mps, k, params)
    lo, hi = lookahead_windows(k, gains.lookahead)
    scale = ramp / ((hi - lo + 1) * eq2_cos(lookahead_average(heading_rad, gains.lookahead)))
    G = np.zeros((k, 2 * k))
    for i in range(k):
        window = np.arange(lo[i], hi[i] + 1)
        G[i, 2 * window] = gains.gamma_l[i] * scale[i]
        G[i, 2 * window + 1] = gains.gamma_h * scale[i] / speed_mps[window]
    return G


@one_blas_thread
def check_update(distance_m: np.ndarray, speed_mps: np.ndarray, heading_rad: np.ndarray,
                 controller: ControllerParams, params: IlcParams,
                 plant: PlantModel | None = None, band: np.ndarray | None = None,
                 start_vertex: int = 0, window: int = WINDOW) -> ConvergenceCheck:
    """Spectral radius and largest singular value of the law's trial-to-trial map about a trial.

    ``speed_mps`` and ``heading_rad`` are the trial's per-vertex speed and heading error (NaN:
    not reached). The map of the feedforward is the law's (``params.law``:
    ``control.laws.REGISTRY``, e.g. p's ``gamma_u I - Gamma B``), with the eq. (3) ramp from the
    trial's ``start_vertex``. Routes longer than ``window`` vertices are
    checked in windows overlapping by half, and the worst window is reported: the lifted
    matrices' entries decay with distance, so the windows see what the whole would (at most
    ``MAX_WINDOWS``, spread over the route). Where no vertex learns (every one within the
    start of the ramp) there is no map: both figures are NaN (not measured).
    """
    n = distance_m.size
    ds, v, h = linearization(distance_m, speed_mps, heading_rad)
    if band is None:
        band = lifted_band(ds, v, h, controller, plant)
    starts = [0] if n <= window else list(range(0, n - window, window // 2)) + [n - window]
    if len(starts) > MAX_WINDOWS:
        starts = [starts[i] for i in np.linspace(0, len(starts) - 1, MAX_WINDOWS).astype(int)]
    law = law_named(params.law)
    rho = sigma = 0.0
    checked = False
    for s in starts:
        e = min(s + window, n)
        B = band_to_dense(band, s, e)
        ramp = learning_ramp(np.arange(s, e), start_vertex, params)
        def gain(s=s, e=e, ramp=ramp) -> np.ndarray:  # eq. (2)'s Gamma, for the laws of it
            return learning_gain(v[s:e], h[s:e], params, ramp)

        M = law.trial_map(B, ramp, gain, params, distance_m[s:e])
        # vertices that never learn (the start of the eq. 3 ramp) keep their feedforward: an
        # eigenvalue of exactly 1 that says nothing about convergence
        active = ramp > 0
        if not active.any():  # a window where nothing learns: no map to check
            continue
        M = M[np.ix_(active, active)]
        rho = max(rho, float(np.max(np.abs(np.linalg.eigvals(M)))))
        sigma = max(sigma, float(np.linalg.norm(M, 2)))
        checked = True
    if not checked:  # no vertex learns (a route shorter than the eq. 3 ramp): not measured
        return ConvergenceCheck(math.nan, math.nan, n, len(starts))
    return ConvergenceCheck(rho, sigma, n, len(starts))
