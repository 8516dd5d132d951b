"""Norm-optimal at 1.0 m/s (issue 14): what it learns from (the start's free response taken
out) and the feedforward bound inside its solve."""

import math
import re

import numpy as np

from tests.helpers.paths import EXP2
from vtr_cli.control.laws import norm_optimal_bounded, norm_optimal_change
from vtr_cli.control.learning import trial_errors
from vtr_cli.control.lifted import (
    PlantModel,
    band_to_dense,
    lifted_band,
    linearization,
    start_response,
)
from vtr_cli.params import ControllerParams, IlcParams
from vtr_cli.sim.drive import drive_repeat, drive_teach
from vtr_cli.sim.scenario import parse_scenario

# experiment 2's robot on a straight 20 m route, without zones or localization noise: the
# only error a trial without feedforward has is its start offset's
STRAIGHT = re.sub(r"(?s)\[\[zones\]\].*?(?=\[localization\])", "", EXP2.read_text())
STRAIGHT = re.sub(r"(?m)^segments = .*$", "segments = [[20.0, 0.0]]", STRAIGHT)
STRAIGHT = STRAIGHT.replace("lateral_noise_m = 0.005", "lateral_noise_m = 0.0").replace(
    "heading_noise_deg = 0.2", "heading_noise_deg = 0.0")


def test_the_start_response_predicts_the_simulated_start_transient():
    """The free response of the lifted model (the paper's z0) to a trial's start, against
    the simulator at 1.0 m/s: from rest, 0.05-0.1 m off, led back by eq. (3)'s blend, the
    robot is still off by more than the samples' 5 mm localization noise past the blend, on
    the other side (its feedback trails the blend). The model must leave at most a quarter of
    that: the next trial starts at another offset, so what a law that fits the last trial
    exactly learns of the start adds sqrt(1 + 0.25^2) - 1 = 3 % to the next trial's error,
    not sqrt(2) - 1 = 41 % as when learned whole."""
    sc = parse_scenario(STRAIGHT)
    assert not sc.zones
    v = drive_teach(sc).vertices
    r = sc.robot
    plant = PlantModel(r.control_rate_hz, r.delay_s, r.lag_s, r.yaw_gain, r.understeer)
    past = np.arange(len(v)) >= sc.ilc.k_ic
    for trial in (1, 2, 3):
        run = drive_repeat(sc, v, trial, 1.0, np.zeros(len(v)), sc.controller, sc.ilc)
        errors = trial_errors(run.steps, len(v))
        lin = linearization(v.distance_m, errors.speed_mps, errors.heading_error_rad)
        z_l, _ = start_response(*lin, errors.first_vertex, errors.start_lateral_error_m,
                                errors.start_heading_error_rad, sc.ilc.k_ic, sc.controller,
                                plant)
        sim = errors.lateral_error_m[past]
        assert np.nanmax(np.abs(sim)) > 0.005
        assert np.nanmax(np.abs(sim - z_l[past])) <= 0.25 * np.nanmax(np.abs(sim))
        # and nothing before the trial's first vertex, or at rest on a route not started
    zero = start_response(*lin, len(v), 0.1, 0.0, 30, sc.controller, plant)
    assert not np.any(zero[0]) and not np.any(zero[1])


def test_a_start_of_unknown_errors_has_no_start_response():
    """Review 2: a trial whose first measured step has a NaN (or infinite) start error gave a
    response of NaN from the start on, and norm-optimal then took every vertex of the trial as
    unmeasured (q = 0) and learned nothing from it; with the start unknown there is no start
    response to take away, so it is zero and the trial's errors are learned as measured."""
    lin = linearization(np.arange(40) * 0.5, np.full(40, 1.0), np.zeros(40))
    for lateral, heading in ((math.nan, 0.0), (0.06, math.inf), (-math.inf, math.nan)):
        z_l, z_h = start_response(*lin, 3, lateral, heading, 10, ControllerParams())
        assert np.all(z_l == 0.0) and np.all(z_h == 0.0)


def _cost(du, omega, e, q, B, p):
    """The norm-optimal cost of a change (e = -z stacked, q its weights)."""
    r = e - B @ du
    return (r @ (q * r) + p.no_r * np.sum((omega + du) ** 2)
            + p.no_s * np.sum(du ** 2))


def test_the_bound_is_inside_the_solve():
    """Issue 14: a vertex whose optimal change lies beyond +-max_ff_dps was clipped after the
    solve, so the correction the others were left to make was not made: on a tight bend at
    1.0 m/s the same vertices were clipped trial after trial while the error past them
    stayed. Bounded, the feedforward stays within the bound and costs less (by the law's own
    cost, on its own model) than the clipped optimum; the vertices the bound holds are at it.
    """
    n = 160
    ds, v, h = np.full(n, 0.2), np.full(n, 1.0), np.zeros(n)
    plant = PlantModel(10.0, 0.15, 0.3, 0.75, 0.5)
    band = lifted_band(ds, v, h, ControllerParams(), plant)
    p = IlcParams(law="norm-optimal")
    d = np.arange(n) * 0.2
    e_l = np.exp(-0.5 * ((d - 16.0) / 0.5) ** 2)  # a sharp miss at 16 m
    e_h = np.zeros(n)
    omega = np.zeros(n)
    ones, keep = np.ones(n), np.zeros(n, dtype=bool)
    bound = math.radians(p.max_ff_dps)
    # the change is linear in the errors: scaled so that its optimum is 2.5x the bound
    e_l *= 2.5 * bound / np.abs(norm_optimal_change(omega, e_l, e_h, v, band, p)).max()
    free = norm_optimal_change(omega, e_l, e_h, v, band, p)
    clipped = np.clip(free, -bound, bound)
    bounded = norm_optimal_bounded(omega, e_l, e_h, v, band, p, ones, keep)
    assert np.abs(bounded).max() <= bound * (1 + 1e-6)
    B = band_to_dense(band)
    e = np.zeros(2 * n)
    e[0::2] = -e_l
    q = np.zeros(2 * n)
    q[0::2], q[1::2] = p.no_q_lateral, p.no_q_heading
    assert _cost(bounded, omega, e, q, B, p) < _cost(clipped, omega, e, q, B, p)
    held = np.abs(free) > bound
    np.testing.assert_allclose(np.abs(bounded[held]), bound, rtol=1e-5)

    at_bound = np.abs(bounded) >= bound * (1 - 1e-5)  # held, and any its neighbours pushed

    def gradient(du):  # of the cost, at the vertices the bound does not hold
        g = -B.T @ (q * (e - B @ du)) + p.no_r * (omega + du) + p.no_s * du
        return np.abs(g[~at_bound]).max()

    # the others are the optimum given the held ones (the cost is flat along them); the
    # clipped optimum's are not (they counted on changes the bound did not let be made)
    scale = np.abs(B.T @ (q * e)).max()
    assert gradient(bounded) < 1e-4 * scale < gradient(clipped)
    # a vertex kept (lost, frozen) is not pinned: it keeps its value whatever the solve says
    keep[held] = True
    np.testing.assert_array_equal(
        norm_optimal_bounded(omega, e_l, e_h, v, band, p, ones, keep)[held], 0.0 + free[held])


def test_the_laws_and_the_check_run_blas_on_one_thread(monkeypatch):
    """Issue 14, Speed: with BLAS on every core, the norm-optimal update of 25,000 vertices at
    1.0 m/s took 12.8 s on a loaded machine instead of 0.25 s (threads spinning against other
    processes on blocks too small to gain from them). The update and the check limit BLAS to
    one thread, whatever the caller allows."""
    from threadpoolctl import threadpool_info, threadpool_limits

    import vtr_cli.control.convergence as convergence
    import vtr_cli.control.laws as laws

    seen = []

    def blas_threads():
        seen.append(max((p["num_threads"] for p in threadpool_info()
                         if p["user_api"] == "blas"), default=1))

    real_change, real_dense = laws.norm_optimal_change, convergence.band_to_dense
    monkeypatch.setattr(laws, "norm_optimal_change",
                        lambda *a, **k: (blas_threads(), real_change(*a, **k))[1])
    monkeypatch.setattr(convergence, "band_to_dense",
                        lambda *a, **k: (blas_threads(), real_dense(*a, **k))[1])
    n = 120
    d = np.arange(n) * 0.2
    ds, v, h = linearization(d, np.full(n, 1.0), np.zeros(n))
    plant = PlantModel(10.0, 0.1, 0.3, 0.85)
    band = lifted_band(ds, v, h, ControllerParams(), plant)
    p = IlcParams(law="norm-optimal")
    with threadpool_limits(limits=4, user_api="blas"):  # a caller that allows more
        laws.apply_law(np.zeros(n), np.full(n, 0.05), np.zeros(n), p, np.zeros(n, bool), d, v,
                       band)
        convergence.check_update(d, v, h, ControllerParams(), p, plant, band)
    assert seen and all(t == 1 for t in seen), seen
