"""The lifted model of the closed loop over a route (paper section IV-B): ``z = z0 + B omega``.

``z = (eL, v sin eH)`` at every vertex and ``B`` block lower-triangular: a feedforward held at
vertex c moves the errors at vertices c, c+1, ... until the feedback has damped its effect.
``B`` is kept as a band (``lifted_band``): column c's response followed for a *time*, the
closed loop's settling time (``response_horizon_s``), not a fixed number of vertices: at
1.0 m/s with 0.2 m vertices the response still held 18 % of its peak 40 vertices on, and with
0.1 m vertices it had not yet peaked there.

The model holds a vertex's feedforward over the vertex's control steps; the controller applies
it linearly between vertices (``tracker.PathController``), a hat over the spacings either side
with the same area (distance x feedforward): the model's box is a simplification of it.

The model is the paper's vertex-step model plus a ``PlantModel`` (delay, first-order lag,
gain; the scenario's robot in the simulator), stepped at the control rate, so that it predicts
what the robot does. The learning laws (``laws``) and the convergence check (``convergence``)
both use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from vtr_cli.control.feedback import MIN_COS_HEADING, MIN_SPEED_MPS
from vtr_cli.control.ilc import blend_approach_rad, blend_reference
from vtr_cli.params import ControllerParams


def one_blas_thread(fn):
    """``fn`` run with BLAS on one thread: the laws' and the check's matrices are blocks of at
    most a few hundred vertices, which threads do not speed up, and on a loaded machine
    (other processes on every core) BLAS threads spinning against them made the norm-optimal
    update of 25,000 vertices at 1.0 m/s take 12.8 s, not 0.25 s (``make bench``, load 15 on
    2 cores)."""
    return threadpool_limits.wrap(limits=1, user_api="blas")(fn)


# a response is followed until it has fallen below this fraction of its peak for good: what
# the band leaves out is then of the order of the linearization's own error or less
HORIZON_TOLERANCE = 1e-5
MIN_SPACING_M = 1e-3  # a vertex's spacing is linearized at this at least
MAX_HORIZON_S = 60.0  # a barely damped loop (gains near instability) is followed this long


@dataclass(frozen=True)
class PlantModel:
    """What the model assumes of the robot's yaw-rate response to a command: a pure delay, a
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


def _impulse_response(speed_mps: float, controller: ControllerParams, plant: PlantModel,
                      steps: int) -> np.ndarray:
    """|z| (the larger of |eL| and |v eH|) of the linearized closed loop at a constant speed
    over ``steps`` control steps after a unit command held for one step, stepped as
    ``lifted_band`` steps it."""
    dt = 1.0 / plant.control_rate_hz
    queue = [0.0] * int(round(plant.delay_s / dt))
    a, hold = _lag(dt, plant.lag_s)
    v, g = speed_mps, float(plant.gain(speed_mps))
    e_l = e_h = r = 0.0
    out = np.zeros(steps)
    for k in range(steps):
        queue.append((-controller.gamma1 * e_l - controller.gamma2 * v * e_h) / v + (k == 0))
        target = g * queue.pop(0)
        e_h_next = e_h + dt * (target + (r - target) * hold)
        r = a * r + (1.0 - a) * target
        e_l, e_h = e_l + dt * v * 0.5 * (e_h + e_h_next), e_h_next
        out[k] = max(abs(e_l), abs(v * e_h))
    return out


def _lag(dt: float, lag_s: float) -> tuple[float, float]:
    """The first-order lag over one control step of a held command: the decay of the yaw
    rate's distance to the command, and the fraction of it left on average over the step
    (the step integrates the yaw rate exactly; 0, 0 without a lag)."""
    if lag_s <= 0:
        return 0.0, 0.0
    a = math.exp(-dt / lag_s)
    return a, lag_s / dt * (1.0 - a)


def response_horizon_s(speed_mps: np.ndarray, controller: ControllerParams,
                       plant: PlantModel) -> float:
    """How long (s) a feedforward's effect lasts: until the closed loop's response (feedback,
    lag, delay) to a one-step command has fallen for good below ``HORIZON_TOLERANCE`` of its
    peak, at the slowest, median and fastest of the speeds driven; at most ``MAX_HORIZON_S``."""
    dt = 1.0 / plant.control_rate_hz
    v = np.asarray(speed_mps, dtype=float)
    v = v[np.isfinite(v)]
    probes = np.unique(np.percentile(np.maximum(v, MIN_SPEED_MPS), [0, 50, 100])) \
        if v.size else np.array([0.35])
    steps = int(round(MAX_HORIZON_S / dt))
    last = 1
    for s in probes:
        z = _impulse_response(float(s), controller, plant, steps)
        above = np.flatnonzero(z > HORIZON_TOLERANCE * z.max())
        last = max(last, int(above[-1]) + 1 if above.size else 1)
    return last * dt


def lifted_band(spacing_m: np.ndarray, speed_mps: np.ndarray, heading_rad: np.ndarray,
                controller: ControllerParams, plant: PlantModel | None = None,
                horizon_s: float | None = None) -> np.ndarray:
    """The lifted ``B`` as a band (K x L x 2): ``band[c, j]`` is z at vertex c + j (0 past the
    route's end), averaged over the control steps at that vertex (as the ILC measures it), for
    a unit feedforward held at vertex c. Each response is followed for ``horizon_s`` (None: the
    closed loop's ``response_horizon_s``) from the start of its vertex; L is the most vertices
    any response reaches in that time, so the cost is linear in K.

    The closed loop is simulated in control steps, linearized about the trial (its speed and
    heading at each vertex): ``eL' = v eH``, ``eH' = r``, the yaw rate ``r`` following the
    plant's gain at that speed times the delayed command through the lag, the command being
    eq. (1)'s feedback plus the feedforward, held over the step: the lag and the heading are
    integrated exactly over it, the lateral error by the trapezoid rule. All K responses step
    in lockstep through time from their own vertex's start, each with the speed and heading of
    the vertex it has reached.
    """
    plant = plant or PlantModel()
    k = spacing_m.size
    dt = 1.0 / plant.control_rate_hz
    if horizon_s is None:
        horizon_s = response_horizon_s(speed_mps, controller, plant)
    horizon = max(int(math.ceil(horizon_s / dt)), 1)
    steps = np.maximum(np.rint(spacing_m / (speed_mps * dt)), 1).astype(int)
    ends = np.cumsum(steps)  # global control step at which each vertex ends
    starts = ends - steps
    # the last vertex each response reaches within the horizon, and so the band's length
    reach = np.minimum(np.searchsorted(ends, starts + horizon, side="left"), k - 1)
    length = int(np.max(reach - np.arange(k))) + 1
    # per global control step (from the route's start): its vertex's speed, the command per
    # unit error, the turning gain; steps past the route's end keep the last vertex's
    total = int(ends[-1])
    vertex_at = np.minimum(np.searchsorted(ends, np.arange(total + horizon), side="right"),
                           k - 1)
    v_at = speed_mps[vertex_at]
    per_v_at = 1.0 / (v_at * np.maximum(np.cos(heading_rad), MIN_COS_HEADING)[vertex_at])
    gain_at = plant.gain(speed_mps)[vertex_at]
    band = np.zeros((k, length, 2))
    chunk = band_chunk(horizon)
    for lo in range(0, k, chunk):
        hi = min(lo + chunk, k)
        band[lo:hi] = _band_rows(lo, hi, starts, steps, horizon, length, v_at, per_v_at,
                                 gain_at, controller, plant)
    tail = max(k - length, 0)  # only the last rows reach past the route's end
    idx = np.arange(tail, k)[:, None] + np.arange(length)[None, :]
    band[tail:][idx >= k] = 0.0
    return band


BAND_CHUNK = 2048  # responses stepped together (bounds the memory of their time series)
# what the time series of the responses stepped together may take: a response's series holds
# its two errors a step (16 B) and their transposed and padded copies while it is averaged
# (16 B more); at 10 Hz and 60 s the BAND_CHUNK responses take 38 MB, and at 1000 Hz one
# response takes 1.9 MB: the chunk is cut so that no rate takes more than at 10 Hz
SERIES_ENTRY_BYTES = 32
SERIES_BYTES = 40 * 2**20


def band_chunk(horizon_steps: int) -> int:
    """How many responses followed for ``horizon_steps`` control steps are stepped together:
    :data:`BAND_CHUNK`, fewer where their time series would pass :data:`SERIES_BYTES`."""
    per = SERIES_ENTRY_BYTES * (horizon_steps + 1)
    return max(1, min(BAND_CHUNK, SERIES_BYTES // per))


def _band_rows(lo: int, hi: int, starts: np.ndarray, steps: np.ndarray, horizon: int,
               length: int, v_at: np.ndarray, per_v_at: np.ndarray, gain_at: np.ndarray,
               controller: ControllerParams, plant: PlantModel) -> np.ndarray:
    """Rows lo .. hi-1 of the band: the responses stepped in lockstep, their z kept per step
    (time-major), then averaged over each vertex's steps."""
    dt = 1.0 / plant.control_rate_hz
    nd = int(round(plant.delay_s / dt))
    a, hold = _lag(dt, plant.lag_s)
    g1, g2 = controller.gamma1, controller.gamma2
    m = hi - lo
    t0 = starts[lo:hi]
    e_l, e_h, r = np.zeros(m), np.zeros(m), np.zeros(m)
    queue = [np.zeros(m) for _ in range(nd)]
    out_l, out_h = np.zeros((horizon + 1, m)), np.zeros((horizon + 1, m))  # row 0 unused
    held = steps[lo:hi]  # the feedforward acts for its own vertex's steps
    for step in range(horizon):
        t = t0 + step
        v = v_at[t]
        queue.append((-g1 * e_l - g2 * v * e_h) * per_v_at[t] + (step < held))
        target = gain_at[t] * queue.pop(0)
        e_h_next = e_h + dt * (target + (r - target) * hold)  # the lag's mean over the step
        r = a * r + (1.0 - a) * target
        e_l = e_l + dt * v * 0.5 * (e_h + e_h_next)
        e_h = e_h_next
        out_l[step + 1] = e_l
        out_h[step + 1] = v * e_h
    # vertex c + j holds the response's steps starts[c + j] - starts[c] .. ends[c + j] - ...,
    # cut to the horizon (a vertex the horizon reaches only partly: the steps it has); summed
    # per vertex along each response's row (response-major, a zero column closing each row)
    k = starts.size
    idx = np.minimum(np.arange(lo, hi)[:, None] + np.arange(length)[None, :], k - 1)
    first = np.minimum(starts[idx] - t0[:, None], horizon)
    last = np.minimum(starts[idx] + steps[idx] - t0[:, None], horizon)
    n = last - first
    row = (np.arange(m) * (horizon + 1))[:, None, None]
    bounds = (np.stack([first, last], axis=2) + row).ravel()
    band = np.empty((m, length, 2))
    for comp, out in enumerate((out_l, out_h)):
        data = np.ascontiguousarray(out[1:].T)  # (m, horizon): z after each step
        data = np.concatenate([data, np.zeros((m, 1))], axis=1).ravel()
        sums = np.add.reduceat(data, bounds)[0::2].reshape(m, length)
        band[:, :, comp] = np.where(n > 0, sums / np.maximum(n, 1), 0.0)
    return band


def start_response(spacing_m: np.ndarray, speed_mps: np.ndarray, heading_rad: np.ndarray,
                   first: int, start_lateral_m: float, start_heading_rad: float, k_ic: int,
                   controller: ControllerParams, plant: PlantModel | None = None,
                   horizon_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The lifted model's free response ``z0`` (paper section IV-B: ``z = z0 + B omega``): the
    errors a trial's start alone makes, per vertex (lateral m, heading rad; 0 where none).

    The trial starts at rest at vertex ``first`` with the start errors, the delay line empty
    and no yaw rate; the feedback of eq. (1) steers relative to eq. (3)'s blend
    (``ilc.blend_reference``), without feedforward. The errors are those relative to the
    blend, as the ILC measures them, before each control step, averaged over each vertex's
    steps; the loop is stepped as ``lifted_band`` steps it, linearized about the trial, over
    the blend and then ``horizon_s`` (None: ``response_horizon_s``) while the rest dies out.
    The start offset is drawn anew every trial, so this part of a trial's errors does not
    repeat; a law that fits the last trial exactly must not learn it. A start of unknown
    (non-finite) errors has no response: zero, the trial's errors are learned as measured."""
    plant = plant or PlantModel()
    k = spacing_m.size
    lateral, heading = np.zeros(k), np.zeros(k)
    if not (0 <= first < k and math.isfinite(start_lateral_m)
            and math.isfinite(start_heading_rad)):
        return lateral, heading
    dt = 1.0 / plant.control_rate_hz
    if horizon_s is None:
        horizon_s = response_horizon_s(speed_mps, controller, plant)
    distance = np.concatenate(([0.0], np.cumsum(spacing_m)[:-1]))
    end = min(first + k_ic, k - 1)
    approach = blend_approach_rad(start_lateral_m, float(distance[end] - distance[first]))
    steps = np.maximum(np.rint(spacing_m / (speed_mps * dt)), 1).astype(int)
    cos_h = np.maximum(np.cos(heading_rad), MIN_COS_HEADING)
    gain = plant.gain(speed_mps)
    g1, g2 = controller.gamma1, controller.gamma2
    a, hold = _lag(dt, plant.lag_s)
    queue = [0.0] * int(round(plant.delay_s / dt))
    e_l, e_h, r = float(start_lateral_m), float(start_heading_rad), 0.0
    left = int(math.ceil(horizon_s / dt))  # control steps to follow past the blend's end
    for c in range(first, k):
        v = float(speed_mps[c])
        ref_l, ref_h = blend_reference(c - first, start_lateral_m, start_heading_rad,
                                       approach, k_ic)
        sum_l = sum_h = 0.0
        for _ in range(steps[c]):
            d_l, d_h = e_l - ref_l, e_h - ref_h
            sum_l, sum_h = sum_l + d_l, sum_h + d_h
            queue.append((-g1 * d_l - g2 * v * d_h) / (v * cos_h[c]))
            target = gain[c] * queue.pop(0)
            e_h_next = e_h + dt * (target + (r - target) * hold)
            r = a * r + (1.0 - a) * target
            e_l, e_h = e_l + dt * v * 0.5 * (e_h + e_h_next), e_h_next
        lateral[c], heading[c] = sum_l / steps[c], sum_h / steps[c]
        if c >= end:
            left -= steps[c]
            if left <= 0:
                break
    return lateral, heading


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
    ds = np.maximum(np.diff(distance_m, append=distance_m[-1] + last), MIN_SPACING_M)
    return ds, v, h
