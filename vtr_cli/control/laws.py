"""Learning laws beyond the paper's P-type update (``--law q-filtered | norm-optimal``).

- ``q-filtered``: eq. (2), then a zero-phase low-pass filter along arc length (a Gaussian with
  its half-amplitude at ``q_cutoff_cpm`` cycles per metre), so that noise and non-repeating
  bumps, which are mostly short, are not learned (Bristow et al. 2006, the Q-filter).
- ``norm-optimal``: the next feedforward minimises
  ``e' Q e + u' R u + du' S du`` over the lifted model of the closed loop linearized about the
  last trial (``e`` the predicted next errors, ``u`` the feedforward, ``du`` its change):
  ``(B' Q B + R + S) du = B' Q e - R u``. ``Q`` weighs lateral error and ``v sin eH``, ``R``
  does the forgetting (a feedforward costs), ``S`` limits the change per trial. ``B`` is banded
  (its responses die out within the closed loop's settling time), so the system is block
  tridiagonal and solved exactly by block elimination: the cost grows linearly with the route.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vtr_cli.control.ilc import bound_feedforward, learn, learning_ramp
from vtr_cli.control.lifted import band_to_dense, one_blas_thread
from vtr_cli.params import IlcParams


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


def _pins(pinned: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per vertex the diagonal weight and right-hand side that hold its change at
    ``pinned`` (finite entries; NaN: free)."""
    if pinned is None:
        return np.zeros(n), np.zeros(n)
    on = np.isfinite(pinned)
    return np.where(on, PIN_WEIGHT, 0.0), np.where(on, PIN_WEIGHT * pinned, 0.0)


def norm_optimal_change(omega: np.ndarray, e_l: np.ndarray, e_h: np.ndarray, speed: np.ndarray,
                        band: np.ndarray, params: IlcParams,
                        pinned: np.ndarray | None = None) -> np.ndarray:
    """The norm-optimal change of the feedforward over the whole route, solved exactly;
    vertices with a finite ``pinned`` change have that one, the others the best given it.

    ``B`` is banded (L vertices), so ``H = B' Q B + R + S`` is block tridiagonal in blocks of
    ``b >= L`` vertices: column block J of ``B`` reaches row blocks J and J+1 only. Block by
    block, H's blocks are built from those two-block columns and eliminated (one solve per
    block, whose result serves the back-substitution too): O(K L^2), linear in the route's
    length, with no windows, and each block's arrays stay small. Not scipy's
    ``solveh_banded``: its solve is quick, but H's band must first be built diagonal by
    diagonal, elementwise, which for a long band costs more than these blocks' BLAS products
    (and ``scipy.sparse``'s product and ``spsolve`` more again).
    """
    n = omega.size
    e, q = _weights(e_l, e_h, speed, params)
    length = band.shape[1]
    b = max(length, BLOCK)
    nb = -(-n // b)
    size = (nb + 1) * b  # padded with vertices that weigh nothing (q = 0)
    qe, qq, u = np.zeros(2 * size), np.zeros(2 * size), np.zeros(size)
    qe[:2 * n], qq[:2 * n], u[:n] = q * e, q, omega
    pin_w, pin_r = np.zeros(size), np.zeros(size)
    pin_w[:n], pin_r[:n] = _pins(pinned, n)
    padded = np.zeros((b, 2 * b + 1, 2))
    ridge = params.no_r + params.no_s
    solved = []  # per block J but the last: D'_J^-1 [H[J, J+1], y'_J]
    D = y = below = None
    for J in range(nb):
        lo = J * b
        # column block J of B, rows of the 2b vertices from lo: row c of a (b x 2b+1) array
        # holding band[lo + c] at its start, read in rows of 2b, lands shifted right by c
        rows = band[lo:lo + b]
        padded[:] = 0.0
        padded[:rows.shape[0], :length] = rows
        skew = padded.reshape(b * (2 * b + 1), 2)[:b * 2 * b].reshape(b, 2 * b, 2)
        col = skew.transpose(1, 2, 0).reshape(4 * b, b)  # (2 x + component, c)
        weighted = qq[2 * lo:2 * lo + 4 * b, None] * col
        H = col.T @ weighted
        H[np.diag_indices(b)] += ridge + pin_w[lo:lo + b]
        r = col.T @ qe[2 * lo:2 * lo + 4 * b] - params.no_r * u[lo:lo + b] + pin_r[lo:lo + b]
        if below is not None:  # eliminate block J-1 (C = H[J-1, J])
            C = below.T @ col[:2 * b]
            X = np.linalg.solve(D, np.column_stack([C, y]))
            solved.append(X)
            H -= C.T @ X[:, :-1]
            r -= C.T @ X[:, -1]
        D, y, below = H, r, weighted[2 * b:]
    x = [np.linalg.solve(D, y)]
    for X in reversed(solved):
        x.append(X[:, -1] - X[:, :-1] @ x[-1])
    return np.concatenate(x[::-1])[:n]


BLOCK = 64  # vertices per block of the norm-optimal solve (at least the band's length)
# a pinned vertex's weight on the distance of its change from the pin: far above any of
# B' Q B's entries (a unit feedforward moves z by well under 1 m per control step), so it
# holds the pin to about 1e-6 of the change while the system stays well conditioned
PIN_WEIGHT = 1e6
PIN_ROUNDS = 4  # at most this many solves pin newly bounded vertices


def norm_optimal_dense(omega, e_l, e_h, speed, band, params, pinned=None) -> np.ndarray:
    """The same change from one dense solve of the whole route (for tests and small routes)."""
    e, q = _weights(e_l, e_h, speed, params)
    B = band_to_dense(band)
    pin_w, pin_r = _pins(pinned, omega.size)
    H = B.T @ (q[:, None] * B)
    H[np.diag_indices_from(H)] += params.no_r + params.no_s + pin_w
    return np.linalg.solve(H, B.T @ (q * e) - params.no_r * omega + pin_r)


def norm_optimal_bounded(previous: np.ndarray, e_l: np.ndarray, e_h: np.ndarray,
                         speed: np.ndarray, band: np.ndarray, params: IlcParams,
                         ramp: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The next feedforward by norm-optimal within the bound +-``max_ff_dps``.

    The cost is minimised over the lifted model as if any feedforward could be applied; a
    vertex whose optimum lies beyond the bound is clipped after the solve, so the change
    the solve counted on there is not made, and what it was to correct stays: at a tight
    bend at 1.0 m/s the same vertices were clipped trial after trial while the error past
    them stayed (0.07-0.11 m on the unseen winding route). So a vertex the bound clips is
    pinned at the bound and the others solved again given it (an active set, growing for
    at most ``PIN_ROUNDS`` solves); ``ramp`` is eq. (3)'s learning ramp, ``keep`` vertices
    keep theirs after all (lost, frozen)."""
    bound = math.radians(params.max_ff_dps)
    pinned = np.full(previous.size, np.nan)
    du = norm_optimal_change(previous, e_l, e_h, speed, band, params)
    for _ in range(PIN_ROUNDS):
        new = previous + ramp * du
        over = (np.abs(new) > bound) & (ramp > 0) & ~keep & np.isnan(pinned)
        if not over.any():
            break
        pinned[over] = (np.sign(new[over]) * bound - previous[over]) / ramp[over]
        du = norm_optimal_change(previous, e_l, e_h, speed, band, params, pinned)
    return previous + ramp * du


@dataclass(frozen=True)
class Law:
    """One learning law, everything the commands need of it in one place: adding a law is
    adding an entry to :data:`REGISTRY`.

    ``gains``: the ``IlcParams`` fields it reads (report's table); ``grid``: ``vtr ilc tune``'s
    default sweep, each setting's values holding its default with one on either side;
    ``update(previous, e_l, e_h, params, keep, distance_m, speed_mps, band, start_vertex)``:
    the next feedforward before ``keep`` and the bound; ``trial_map(B, ramp, gain, params,
    distance_m)``: its trial-to-trial map of the feedforward over a window (``gain()`` gives
    eq. 2's ``Gamma``); ``repeating_errors``: it learns from the errors less the lifted
    model's response to the trial's start (``learning.repeating_errors``); ``check``: a
    problem with its settings (key, message), or None."""

    name: str
    gains: tuple[str, ...]
    grid: dict[str, tuple[float, ...]]
    update: Callable[..., np.ndarray]
    trial_map: Callable[..., np.ndarray]
    repeating_errors: bool = False
    check: Callable[[IlcParams], tuple[str, str] | None] = field(default=lambda p: None)


def _p_update(previous, e_l, e_h, params, keep, distance_m, speed_mps, band, start_vertex):
    return learn(previous, e_l, e_h, params, start_vertex=start_vertex, speed_mps=speed_mps)


def _q_update(previous, e_l, e_h, params, keep, distance_m, speed_mps, band, start_vertex):
    return q_filter(_p_update(previous, e_l, e_h, params, keep, distance_m, speed_mps, band,
                              start_vertex), distance_m, params.q_cutoff_cpm)


def _no_update(previous, e_l, e_h, params, keep, distance_m, speed_mps, band, start_vertex):
    return norm_optimal_bounded(previous, e_l, e_h, speed_mps, band, params,
                                learning_ramp(np.arange(previous.size), start_vertex, params),
                                np.asarray(keep, dtype=bool))


def _p_map(B, ramp, gain, params, distance_m):
    """``gamma_u I - Gamma B``."""
    return params.gamma_u * np.eye(B.shape[1]) - gain() @ B


def _q_map(B, ramp, gain, params, distance_m):
    """``F (gamma_u I - Gamma B)``, ``F`` the filter."""
    return gaussian_filter_matrix(distance_m, params.q_cutoff_cpm) @ _p_map(B, ramp, gain,
                                                                           params, distance_m)


def _no_map(B, ramp, gain, params, distance_m):
    """``I - W K (B' Q B + R)`` with ``K = (B' Q B + R + S)^-1``, ``W`` the eq. (3) ramp."""
    k = B.shape[1]
    q = np.tile([params.no_q_lateral, params.no_q_heading], k)
    BQB = B.T @ (q[:, None] * B)
    R = params.no_r * np.eye(k)
    K = np.linalg.inv(BQB + R + params.no_s * np.eye(k))
    return np.eye(k) - ramp[:, None] * (K @ (BQB + R))


def _no_check(params: IlcParams) -> tuple[str, str] | None:
    if params.no_r + params.no_s <= 0:
        return "no_s", "no_r + no_s must be > 0 for the norm-optimal law"
    return None


_P_GAINS = ("gamma_u", "gamma_l", "gamma_h", "lookahead")
REGISTRY: dict[str, Law] = {law.name: law for law in (
    Law("p", _P_GAINS,
        {"gamma_l": (0.3, 0.6, 1.0), "gamma_h": (0.5, 1.0, 1.5), "lookahead": (3, 5, 8)},
        _p_update, _p_map),
    Law("q-filtered", (*_P_GAINS, "q_cutoff_cpm"),
        {"gamma_l": (0.3, 0.6, 1.0), "gamma_h": (0.5, 1.0, 1.5),
         "q_cutoff_cpm": (0.25, 0.5, 1.0)},
        _q_update, _q_map),
    Law("norm-optimal", ("no_q_lateral", "no_q_heading", "no_r", "no_s"),
        {"no_q_heading": (0.1, 1.0, 10.0), "no_r": (1e-3, 1e-2, 1e-1),
         "no_s": (0.03, 0.1, 0.3)},
        _no_update, _no_map, repeating_errors=True, check=_no_check),
)}
LAWS = tuple(REGISTRY)  # the law names, in the order the commands list them


def law_named(name: str) -> Law:
    """The law called ``name``; ValueError naming the known ones otherwise."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown learning law {name!r}; use {', '.join(LAWS)}") from None


@one_blas_thread
def apply_law(previous: np.ndarray, e_l: np.ndarray, e_h: np.ndarray, params: IlcParams,
              keep: np.ndarray, distance_m: np.ndarray, speed_mps: np.ndarray,
              band: np.ndarray | None, start_vertex: int = 0) -> np.ndarray:
    """The next trial's feedforward by ``params.law``, learning faded in from the trial's
    ``start_vertex`` (eq. 3); ``keep`` vertices (lost, frozen) keep theirs, and the result is
    bounded to +-``max_ff_dps``."""
    previous = np.asarray(previous, dtype=float)
    new = law_named(params.law).update(previous, e_l, e_h, params, keep, distance_m, speed_mps,
                                       band, start_vertex)
    return bound_feedforward(np.where(keep, previous, new), params)
