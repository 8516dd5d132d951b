"""The convergence check of section IV-B: the lifted model and what it predicts."""

import dataclasses
import math

import numpy as np
import pytest

from vtr_cli.control.convergence import MARGIN, check_update, learning_gain
from vtr_cli.control.feedback import feedback_yaw_rate
from vtr_cli.control.ilc import growing_vertices
from vtr_cli.control.laws import (
    norm_optimal_change,
    norm_optimal_dense,
    q_filter,
)
from vtr_cli.control.lifted import PlantModel, band_to_dense, lifted_band
from vtr_cli.params import ControllerParams, IlcParams
from vtr_cli.sim.robot import Robot, RobotState
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import RobotParams
from vtr_cli.sim.terrain import Terrain

ROBOT = PlantModel(10.0, 0.1, 0.3, 0.85)  # experiment 1's robot
# the same robot in the simulator, on flat ground, without understeer or speed limits
SIM_ROBOT = RobotParams(10.0, 0.3, 0.1, 0.85, 0.0, 1000.0, accel_mps2=20.0, slope_yaw_per_m=0.0,
                        slope_yaw_speed_s_per_m=0.0, slope_slip=0.0)


def _route(n=150, v=0.35):
    return np.arange(n) * 0.2, np.full(n, v), np.zeros(n)


def _untruncated(spacing, v, h, plant=ROBOT):
    """The band followed for 60 s: every response has died out long before."""
    return lifted_band(spacing, v, h, ControllerParams(), plant, horizon_s=60.0)


def test_lifted_model_is_causal_and_steers_the_right_way():
    d, v, h = _route(60)
    B = band_to_dense(lifted_band(np.full(60, 0.2), v, h, ControllerParams(), ROBOT))
    assert B.shape == (120, 60)
    for c in (5, 30):
        assert np.all(B[: 2 * c, c] == 0.0)  # nothing before the vertex it acts at
    # a left (positive) feedforward drives the robot left: lateral error grows first
    assert B[2 * 12, 10] > 0


def _robot_response(c, n, v, spacing, delta=1e-4):
    """z per vertex (the mean over the control steps there) of the simulated robot under the
    eq. (1) feedback, for a small feedforward ``delta`` held at vertex c, divided by delta."""
    route = build_route(((n * spacing + 5.0, 0.0),))
    robot = Robot(SIM_ROBOT, Terrain(route, ()), RobotState(0.0, 0.0, 0.0, v))
    g = ControllerParams()
    sums, counts = np.zeros((n, 2)), np.zeros(n)
    st = robot.state
    while st.x_m < n * spacing - 1e-9:
        i = int(math.floor(st.x_m / spacing + 1e-9))
        w = feedback_yaw_rate(st.y_m, st.yaw_rad, v, g.gamma1, g.gamma2) + delta * (i == c)
        st = robot.step(v, w)
        sums[i] += (st.y_m, v * math.sin(st.yaw_rad))
        counts[i] += 1
    return sums / np.maximum(counts, 1)[:, None] / delta


@pytest.mark.parametrize(("speed", "spacing"), [(0.5, 0.2), (1.0, 0.2), (1.0, 0.1)])
def test_the_band_predicts_the_simulated_robot(speed, spacing):
    """The lifted model against the simulator's robot (vtr_cli.sim.robot: 5 Euler sub-steps a
    control step) driven by the feedback law: a column of B is the robot's response to a
    feedforward pulse, within 5 % of its peak (the sub-steps' own first-order error is about
    h / (2 lag) = 3 %), and nothing the band leaves out is above 1e-3 of the peak."""
    n, c = 200, 20
    band = lifted_band(np.full(n, spacing), np.full(n, speed), np.zeros(n), ControllerParams(),
                       ROBOT)
    ref = _robot_response(c, n, speed, spacing)
    length = band.shape[1]
    model = np.zeros((n, 2))
    model[c:c + length] = band[c, :n - c]
    peak = np.abs(ref).max()
    assert np.abs(model - ref).max() < 0.05 * peak
    assert np.abs(ref[c + length:]).max() < 1e-3 * peak


@pytest.mark.parametrize("spacing", [0.2, 0.1])
def test_the_band_is_not_truncated_at_speed(spacing):
    """Issue 14 defect 3: with a band of 40 vertices, at 1.0 m/s and 0.2 m vertices 18 % of
    the response's peak was still there at its end (0.1 m: not yet peaked). The band's horizon
    is a time: against the same model followed for 60 s, nothing left out exceeds 1e-3 of the
    peak (two orders under the model's own error against the robot, above)."""
    rng = np.random.default_rng(3)
    n = 400
    v = rng.uniform(0.9, 1.0, n)
    h = rng.uniform(-0.1, 0.1, n)
    ds = np.full(n, spacing)
    band = lifted_band(ds, v, h, ControllerParams(), ROBOT)
    full = _untruncated(ds, v, h)
    length = band.shape[1]
    assert length > 40 * 0.2 / spacing  # longer than the fixed 40 vertices were
    for c in (0, 100, 250):
        peak = np.abs(full[c]).max()
        assert np.abs(band[c] - full[c, :length]).max() < 1e-3 * peak
        assert np.abs(full[c, length:]).max() < 1e-3 * peak


def test_learning_gain_is_the_lookahead_of_eq_2():
    v = np.full(20, 0.5)
    as_given = dataclasses.replace(IlcParams(), ic_learning_ramp=False, gain_speed_mps=0.0)
    G = learning_gain(v, np.zeros(20), as_given, np.ones(20))
    row = G[3]
    assert np.flatnonzero(row[0::2]).tolist() == [5, 6, 7, 8]  # vertices i+2 .. i+m, m = 5
    np.testing.assert_allclose(row[10], 0.6 / 4)
    np.testing.assert_allclose(row[11], 1.0 / 4 / 0.5)  # sin eH = z2 / v
    assert np.flatnonzero(G[19][0::2]).tolist() == [19]  # cut to the last vertex


def test_learning_gain_follows_the_laws_speed_schedule():
    """Twice the gain speed (0.35 m/s): the check's operator has the law's lookahead of 10
    vertices and half its gamma_l, with gamma_h as given (``ilc.eq2_gains``)."""
    v = np.full(30, 0.7)
    G = learning_gain(v, np.zeros(30), dataclasses.replace(IlcParams(), ic_learning_ramp=False),
                      np.ones(30))
    row = G[3]
    assert np.flatnonzero(row[0::2]).tolist() == list(range(5, 14))  # i+2 .. i+10
    np.testing.assert_allclose(row[10], 0.3 / 9)
    np.testing.assert_allclose(row[11], 1.0 / 9 / 0.7)


def test_what_the_check_says_of_gains():
    d, v, h = _route()
    c = ControllerParams()
    default = check_update(d, v, h, c, IlcParams(), ROBOT)
    forgetting = check_update(d, v, h, c, dataclasses.replace(IlcParams(), gamma_u=0.9), ROBOT)
    greedy = check_update(d, v, h, c, dataclasses.replace(IlcParams(), gamma_l=2.5, gamma_h=5.0),
                          ROBOT)
    # the paper's gains with gamma_u = 1: marginal, within MARGIN of 1 on either side
    assert abs(default.spectral_radius - 1.0) < MARGIN and not default.diverges
    assert forgetting.converges  # gamma_u < 1 pulls every mode inside the unit circle
    assert greedy.diverges and greedy.spectral_radius > 2


def test_long_routes_are_checked_in_windows():
    """The windowed check of a 1,000-vertex route against the whole route's dense map, on a
    trial whose speed and heading vary: the worst window sees the whole's radius."""
    rng = np.random.default_rng(6)
    n = 1000
    d = np.arange(n) * 0.2
    v = 0.35 + 0.3 * (np.arange(n) > 600) + rng.uniform(-0.02, 0.02, n)
    h = rng.uniform(-0.05, 0.05, n)
    res = check_update(d, v, h, ControllerParams(), IlcParams(law="q-filtered"), ROBOT)
    whole = check_update(d, v, h, ControllerParams(), IlcParams(law="q-filtered"), ROBOT,
                         window=n)
    assert res.windows > 1 and whole.windows == 1
    assert abs(res.spectral_radius - whole.spectral_radius) < 0.02


def test_growing_vertices():
    a = np.array([0.01, 0.05, 0.10, 0.2])
    b = np.array([0.03, 0.07, 0.105, 0.1])  # vertex 2 grew by less than the tolerance
    c = np.array([0.05, 0.09, 0.20, 0.3])
    np.testing.assert_array_equal(growing_vertices([a, b, c], 0.01), [True, True, False, False])
    assert not growing_vertices([b, c], 0.01).any()  # needs two trials of growth


def test_norm_optimal_block_solve_matches_the_untruncated_dense_solve():
    """The banded block solve of the whole route against one dense solve with the untruncated
    model (60 s responses): they differ by what the band leaves out (1e-5 of a response's
    peak) times the solve's sensitivity to it, under 1e-3 of the change."""
    rng = np.random.default_rng(4)
    n = 700
    d, v, h = np.arange(n) * 0.2, rng.uniform(0.3, 1.0, n), rng.uniform(-0.1, 0.1, n)
    ds = np.full(n, 0.2)
    band = lifted_band(ds, v, h, ControllerParams(), ROBOT)
    e_l = 0.1 * np.sin(d / 3.0) + 0.01 * rng.standard_normal(n)
    e_h = 0.05 * np.cos(d / 3.0)
    e_l[100:110] = np.nan  # lost there: no weight
    omega = 0.02 * rng.standard_normal(n)
    p = IlcParams(law="norm-optimal")
    blocks = norm_optimal_change(omega, e_l, e_h, v, band, p)
    dense = norm_optimal_dense(omega, e_l, e_h, v, _untruncated(ds, v, h), p)
    assert np.abs(dense).max() > 0.01
    assert np.abs(blocks - dense).max() < 1e-3 * np.abs(dense).max()


def test_q_filter_is_zero_phase_and_passes_the_slow():
    d = np.arange(500) * 0.2
    slow, fast = np.sin(2 * np.pi * 0.05 * d), np.sin(2 * np.pi * 2.0 * d)
    out = q_filter(slow + fast, d, 0.5)
    inner = slice(50, 450)
    assert np.abs(out[inner] - slow[inner]).max() < 0.02  # 0.05 cycles/m kept, no lag
    assert np.abs(q_filter(fast, d, 0.5)[inner]).max() < 0.01  # 2 cycles/m removed


def test_each_law_converges_by_the_check():
    d, v, h = _route()
    for law in ("q-filtered", "norm-optimal"):
        res = check_update(d, v, h, ControllerParams(), IlcParams(law=law), ROBOT)
        assert res.converges, (law, res)


def test_the_checks_gain_is_the_laws_linearization():
    """Issue 14 defect 5: the check's Gamma (eq. 2's linear model) and the law had drifted
    (cos of the lookahead mean heading in the law, cos at vertex i in the model). On a trial
    whose heading error varies along the route, Gamma acting on e = -z must be the law's
    change for a small lateral error (exact: the law is linear in eL) and for a small heading
    error (to second order in the heading)."""
    from vtr_cli.control.ilc import p_update

    n = 30
    rng = np.random.default_rng(8)
    v = rng.uniform(0.3, 1.0, n)
    h = 0.5 * np.sin(np.arange(n) / 3.0)  # up to 29 deg: cos differs by 12 % along a window
    p = dataclasses.replace(IlcParams(), ic_learning_ramp=False)
    G = learning_gain(v, h, p, np.ones(n))
    base = p_update(np.zeros(n), np.zeros(n), h, p, v)  # the law at the trial's speeds
    for j in (5, 12, 20):
        d = np.zeros(n)
        d[j] = 1e-6
        law = (p_update(np.zeros(n), d, h, p, v) - base) / 1e-6
        np.testing.assert_allclose(G[:, 2 * j] * -1.0, law, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("law", ["p", "q-filtered", "norm-optimal"])
def test_a_route_where_no_vertex_learns_is_not_measured(law):
    """Two vertices, a trial that started at the last one (a 1-frame log): eq. (3)'s ramp is
    zero at both, no vertex learns, so there is no trial-to-trial map; NaN figures, not a
    zero-size reduction (issue 26, defect 2)."""
    d, v, h = _route(2)
    c = check_update(d, v, h, ControllerParams(), IlcParams(law=law), ROBOT, start_vertex=1)
    assert math.isnan(c.spectral_radius) and math.isnan(c.max_singular_value)
    assert not c.converges and not c.diverges and c.vertices == 2
