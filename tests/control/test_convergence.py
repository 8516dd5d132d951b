"""The convergence check of section IV-B: the lifted model and what it predicts."""

import dataclasses

import numpy as np

from vtr_cli.control.convergence import (
    PlantModel,
    band_to_dense,
    check_update,
    learning_gain,
    lifted_band,
)
from vtr_cli.control.ilc import growing_vertices
from vtr_cli.control.laws import (
    gaussian_filter_matrix,
    norm_optimal_change,
    norm_optimal_dense,
    q_filter,
)
from vtr_cli.params import ControllerParams, IlcParams

ROBOT = PlantModel(10.0, 0.1, 0.3, 0.85)  # experiment 1's robot at 0.35 m/s


def _route(n=150, v=0.35):
    return np.arange(n) * 0.2, np.full(n, v), np.zeros(n)


def test_lifted_model_is_causal_and_dies_out():
    d, v, h = _route(60)
    B = band_to_dense(lifted_band(np.full(60, 0.2), v, h, ControllerParams(), ROBOT))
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


def _reference_response(ds, v, h, c, plant, n):
    """z at every vertex for a unit feedforward at vertex c, by a plain scalar simulation."""
    dt = 1.0 / plant.control_rate_hz
    a = np.exp(-dt / plant.lag_s)
    queue = [0.0] * round(plant.delay_s / dt)
    e_l = e_h = r = 0.0
    out = np.zeros((n, 2))
    g = ControllerParams()
    for i in range(c, n):
        steps = max(int(round(ds[i] / (v[i] * dt))), 1)
        acc = np.zeros(2)
        for _ in range(steps):
            queue.append((-g.gamma1 * e_l - g.gamma2 * v[i] * e_h) / (v[i] * np.cos(h[i]))
                         + (1.0 if i == c else 0.0))
            r = a * r + (1 - a) * plant.yaw_gain * queue.pop(0)
            e_l, e_h = e_l + dt * v[i] * e_h, e_h + dt * r
            acc += (e_l, v[i] * e_h)
        out[i] = acc / steps
    return out


def test_band_matches_a_plain_simulation():
    rng = np.random.default_rng(3)
    n = 80
    ds = np.where(rng.random(n) < 0.3, rng.uniform(0.05, 0.2, n), 0.2)  # turns: short vertices
    v, h = rng.uniform(0.3, 0.6, n), rng.uniform(-0.1, 0.1, n)
    band = lifted_band(ds, v, h, ControllerParams(), ROBOT)
    B = band_to_dense(band)
    length = band.shape[1]
    for c in (0, 17, 60):
        ref = _reference_response(ds, v, h, c, ROBOT, n)
        inside = slice(0, c + length)
        np.testing.assert_allclose(B[0::2, c][inside], ref[inside, 0], atol=1e-9)
        np.testing.assert_allclose(B[1::2, c][inside], ref[inside, 1], atol=1e-9)
        # what the band cuts off has died out
        assert np.abs(ref[c + length:]).max(initial=0) < 1e-3 * np.abs(ref).max()


def test_norm_optimal_windows_match_the_dense_solve():
    """The windowed solve against one dense solve of a 700-vertex route: the truncation error
    is bounded by the band's decay, here below 1e-6 of the change."""
    rng = np.random.default_rng(4)
    n = 700
    d, v, h = np.arange(n) * 0.2, rng.uniform(0.3, 0.6, n), rng.uniform(-0.1, 0.1, n)
    band = lifted_band(np.full(n, 0.2), v, h, ControllerParams(), ROBOT)
    e_l = 0.1 * np.sin(d / 3.0) + 0.01 * rng.standard_normal(n)
    e_h = 0.05 * np.cos(d / 3.0)
    e_l[100:110] = np.nan  # lost there: no weight
    omega = 0.02 * rng.standard_normal(n)
    p = IlcParams(law="norm-optimal")
    windowed = norm_optimal_change(omega, e_l, e_h, v, band, p)
    dense = norm_optimal_dense(omega, e_l, e_h, v, band, p)
    assert np.abs(dense).max() > 0.01
    assert np.abs(windowed - dense).max() < 1e-6 * np.abs(dense).max() + 1e-9


def test_q_filter_is_zero_phase_and_passes_the_slow():
    d = np.arange(500) * 0.2
    slow, fast = np.sin(2 * np.pi * 0.05 * d), np.sin(2 * np.pi * 2.0 * d)
    out = q_filter(slow + fast, d, 0.5)
    inner = slice(50, 450)
    assert np.abs(out[inner] - slow[inner]).max() < 0.02  # 0.05 cycles/m kept, no lag
    assert np.abs(q_filter(fast, d, 0.5)[inner]).max() < 0.01  # 2 cycles/m removed
    F = gaussian_filter_matrix(d[:50], 0.5)
    np.testing.assert_allclose(F.sum(axis=1), 1.0)


def test_each_law_converges_by_the_check():
    d, v, h = _route()
    for law in ("q-filtered", "norm-optimal"):
        res = check_update(d, v, h, ControllerParams(), IlcParams(law=law), ROBOT)
        assert res.converges, (law, res)
