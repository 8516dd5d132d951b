"""Learning laws beyond the paper's P-type update (``--law q-filtered | norm-optimal``).

- ``q-filtered``: eq. (2), then a zero-phase low-pass filter along arc length (a Gaussian with
  its half-amplitude at ``q_cutoff_cpm`` cycles per metre), so that noise and non-repeating
  bumps, which are mostly short, are not learned (Bristow et al. 2006, the Q-filter).
- ``norm-optimal``: the next feedforward minimises
  ``e' Q e + u' R u + du' S du`` over the lifted model of the closed loop linearized about the
  last trial (``e`` the predicted next errors, ``u`` the feedforward, ``du`` its change):
  ``(B' Q B + R + S) du = B' Q e - R u``. ``Q`` weighs lateral error and ``v sin eH``, ``R``
  does the forgetting (a feedforward costs), ``S`` limits the change per trial. ``B`` is banded
  (its responses die out within ``BAND_VERTICES``), so the system is solved in overlapping
  windows: the cost grows linearly with the route.
"""

from __future__ import annotations

import math

import numpy as np

from vtr_cli.control.convergence import band_to_dense
from vtr_cli.params import IlcParams

LAWS = ("p", "q-filtered", "norm-optimal")
WINDOW = 240  # unknowns per norm-optimal window
MARGIN = 60  # of each window, this many at either end are solved but not kept


def _sigma_m(cutoff_cpm: float) -> float:
    """The Gaussian's sigma (m) whose response exp(-2 pi^2 sigma^2 f^2) halves at the cut-off."""
    return math.sqrt(math.log(2.0) / 2.0) / (math.pi * cutoff_cpm)


def gaussian_filter_matrix(distance_m: np.ndarray, cutoff_cpm: float) -> np.ndarray:
    """The zero-phase Gaussian low-pass along arc length (rows normalised to sum 1).

    Its response is exp(-2 pi^2 sigma^2 f^2); sigma puts the half amplitude at ``cutoff_cpm``.
    """
    sigma = _sigma_m(cutoff_cpm)
    d = np.asarray(distance_m, dtype=float)
    w = np.exp(-0.5 * ((d[:, None] - d[None, :]) / sigma) ** 2)
    return w / w.sum(axis=1, keepdims=True)


def q_filter(values: np.ndarray, distance_m: np.ndarray, cutoff_cpm: float) -> np.ndarray:
    """``values`` smoothed by the zero-phase Gaussian along arc length, in windows (linear
    cost: the kernel is negligible beyond 4 sigma)."""
    sigma = _sigma_m(cutoff_cpm)
    d = np.asarray(distance_m, dtype=float)
    v = np.asarray(values, dtype=float)
    lo = np.searchsorted(d, d - 4 * sigma)
    hi = np.searchsorted(d, d + 4 * sigma, side="right")
    out = np.empty_like(v)
    for i in range(d.size):
        w = np.exp(-0.5 * ((d[lo[i]:hi[i]] - d[i]) / sigma) ** 2)
        out[i] = w @ v[lo[i]:hi[i]] / w.sum()
    return out


def _weights(e_l: np.ndarray, e_h: np.ndarray, speed: np.ndarray, params: IlcParams):
    """e = -z stacked per vertex (lateral, v sin eH) and its diagonal Q (0 where unmeasured)."""
    known = np.isfinite(e_l) & np.isfinite(e_h)
    e = np.zeros(2 * e_l.size)
    e[0::2] = -np.where(known, e_l, 0.0)
    e[1::2] = -np.where(known, speed * np.sin(np.where(known, e_h, 0.0)), 0.0)
    q = np.zeros(2 * e_l.size)
    q[0::2] = np.where(known, params.no_q_lateral, 0.0)
    q[1::2] = np.where(known, params.no_q_heading, 0.0)
    return e, q


def norm_optimal_change(omega: np.ndarray, e_l: np.ndarray, e_h: np.ndarray, speed: np.ndarray,
                        band: np.ndarray, params: IlcParams, window: int = WINDOW,
                        margin: int = MARGIN) -> np.ndarray:
    """The norm-optimal change of the feedforward, solved in overlapping windows of ``window``
    unknowns whose ``margin`` at either end is dropped (except at the route's ends)."""
    n = omega.size
    e, q = _weights(e_l, e_h, speed, params)
    du = np.zeros(n)
    keep = window - 2 * margin
    lo = 0
    while True:
        a = max(lo - margin, 0)
        b = min(a + window, n)
        sol = _solve(band_to_dense(band, a, b), q[2 * a:2 * b], e[2 * a:2 * b], omega[a:b],
                     params)
        top = n if b == n else lo + keep
        du[lo:top] = sol[lo - a:top - a]
        if top >= n:
            return du
        lo = top


def norm_optimal_dense(omega, e_l, e_h, speed, band, params) -> np.ndarray:
    """The same change from one dense solve of the whole route (for tests and small routes)."""
    e, q = _weights(e_l, e_h, speed, params)
    return _solve(band_to_dense(band), q, e, omega, params)


def _solve(B: np.ndarray, q: np.ndarray, e: np.ndarray, omega: np.ndarray,
           params: IlcParams) -> np.ndarray:
    """``(B' Q B + R + S) du = B' Q e - R u`` for one block of the route."""
    H = B.T @ (q[:, None] * B)
    H[np.diag_indices_from(H)] += params.no_r + params.no_s
    return np.linalg.solve(H, B.T @ (q * e) - params.no_r * omega)


def apply_law(previous: np.ndarray, e_l: np.ndarray, e_h: np.ndarray, params: IlcParams,
              keep: np.ndarray, distance_m: np.ndarray, speed_mps: np.ndarray,
              band: np.ndarray | None) -> np.ndarray:
    """The next trial's feedforward by ``params.law``; ``keep`` vertices (lost, frozen) keep
    theirs, and the result is bounded to +-``max_ff_dps``."""
    from vtr_cli.control.ilc import learn, learning_ramp

    previous = np.asarray(previous, dtype=float)
    if params.law == "p":
        return learn(previous, e_l, e_h, params, keep=keep)
    if params.law == "q-filtered":
        new = q_filter(learn(previous, e_l, e_h, params), distance_m, params.q_cutoff_cpm)
    elif params.law == "norm-optimal":
        du = norm_optimal_change(previous, e_l, e_h, speed_mps, band, params)
        new = previous + learning_ramp(previous.size, 0, params) * du
    else:
        raise ValueError(f"unknown learning law {params.law!r}")
    bound = math.radians(params.max_ff_dps)
    return np.clip(np.where(keep, previous, new), -bound, bound)
