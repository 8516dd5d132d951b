"""The convergence check of section IV-B: the lifted model and what it predicts."""

import dataclasses

import numpy as np

from vtr_cli.control.convergence import PlantModel, check_update, learning_gain, lifted_model
from vtr_cli.control.ilc import growing_vertices
from vtr_cli.params import ControllerParams, IlcParams

ROBOT = PlantModel(10.0, 0.1, 0.3, 0.85)  # experiment 1's robot at 0.35 m/s


def _route(n=150, v=0.35):
    return np.arange(n) * 0.2, np.full(n, v), np.zeros(n)


def test_lifted_model_is_causal_and_dies_out():
    d, v, h = _route(60)
    B = lifted_model(np.full(60, 0.2), v, h, ControllerParams(), ROBOT)
    assert B.shape == (120, 60)
    for c in (5, 30):
        assert np.all(B[: 2 * c, c] == 0.0)  # nothing before the vertex it acts at
        col = np.abs(B[:, c])
        assert col.max() > 0 and col[2 * (c + 25):].max() < 1e-3 * col.max()  # damped
    # a left (positive) feedforward drives the robot left: lateral error grows first
    assert B[2 * 12, 10] > 0


def test_learning_gain_is_the_lookahead_of_eq_2():
    v = np.full(20, 0.5)
    G = learning_gain(v, np.zeros(20), dataclasses.replace(IlcParams(), ic_learning_ramp=False))
    row = G[3]
    assert np.flatnonzero(row[0::2]).tolist() == [5, 6, 7, 8]  # vertices i+2 .. i+m, m = 5
    np.testing.assert_allclose(row[10], 0.6 / 4)
    np.testing.assert_allclose(row[11], 1.0 / 4 / 0.5)  # sin eH = z2 / v
    assert np.flatnonzero(G[19][0::2]).tolist() == [19]  # cut to the last vertex


def test_what_the_check_says_of_gains():
    d, v, h = _route()
    c = ControllerParams()
    default = check_update(d, v, h, c, IlcParams(), ROBOT)
    forgetting = check_update(d, v, h, c, dataclasses.replace(IlcParams(), gamma_u=0.9), ROBOT)
    greedy = check_update(d, v, h, c, dataclasses.replace(IlcParams(), gamma_l=2.5, gamma_h=5.0),
                          ROBOT)
    assert not default.diverges and default.spectral_radius < 1.05  # the paper's: marginal
    assert forgetting.converges  # gamma_u < 1 pulls every mode inside the unit circle
    assert greedy.diverges and greedy.spectral_radius > 2
    assert default.max_singular_value >= default.spectral_radius  # ||M|| >= rho(M)


def test_long_routes_are_checked_in_windows():
    d, v, h = _route(1000)
    res = check_update(d, v, h, ControllerParams(), IlcParams(), ROBOT)
    short = check_update(*_route(400), ControllerParams(), IlcParams(), ROBOT)
    assert res.windows > 1 and abs(res.spectral_radius - short.spectral_radius) < 0.02


def test_growing_vertices():
    a = np.array([0.01, 0.05, 0.10, 0.2])
    b = np.array([0.03, 0.07, 0.105, 0.1])  # vertex 2 grew by less than the tolerance
    c = np.array([0.05, 0.09, 0.20, 0.3])
    np.testing.assert_array_equal(growing_vertices([a, b, c], 0.01), [True, True, False, False])
    assert not growing_vertices([b, c], 0.01).any()  # needs two trials of growth
