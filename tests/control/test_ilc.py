import math

import numpy as np
import pytest

from vtr_cli.control.ilc import (
    initial_condition_weight,
    learn,
    lookahead_average,
    p_update,
    vertex_errors,
)
from vtr_cli.params import IlcParams


def test_lookahead_window_and_its_end():
    e = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    # m = 3: mean over i+2 .. i+3, clipped to the last vertex
    np.testing.assert_allclose(lookahead_average(e, 3), [0.25, 0.35, 0.45, 0.5, 0.5, 0.5])
    # NaN (unvisited) entries are left out of the mean
    e2 = np.array([0.0, 0.0, np.nan, 0.4, np.nan, np.nan])
    got = lookahead_average(e2, 3)
    assert got[0] == pytest.approx(0.4)
    assert np.isnan(got[3])


def test_eq2_one_update_with_forgetting():
    params = IlcParams(gamma_u=0.5, gamma_l=1.0, gamma_h=0.0, lookahead=3, max_ff_dps=90.0)
    omega = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    e_l = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    got = p_update(omega, e_l, np.zeros(6), params)
    np.testing.assert_allclose(got, [0.05 - 0.25, -0.35, -0.45, -0.5, -0.5, -0.5])


def test_eq2_heading_term_and_bound():
    params = IlcParams(gamma_u=1.0, gamma_l=0.0, gamma_h=1.0, lookahead=5, max_ff_dps=90.0)
    got = p_update(np.zeros(8), np.zeros(8), np.full(8, 0.1), params)
    np.testing.assert_allclose(got, -math.tan(0.1))
    tight = IlcParams(gamma_u=1.0, gamma_l=100.0, gamma_h=0.0, lookahead=5, max_ff_dps=10.0)
    got = p_update(np.zeros(8), np.full(8, 1.0), np.zeros(8), tight)
    np.testing.assert_allclose(got, -math.radians(10.0))


def test_unmeasured_vertices_keep_their_feedforward():
    params = IlcParams(gamma_u=0.5, lookahead=2)
    omega = np.array([0.2, 0.2, 0.2, 0.2])
    e = np.array([0.1, 0.1, np.nan, np.nan])
    got = p_update(omega, e, np.where(np.isnan(e), np.nan, 0.0), params)
    np.testing.assert_allclose(got, 0.2)  # every lookahead window holds only NaN


def test_vertex_errors_mean_and_gaps():
    step_vertex = np.array([0, 0, 1, 3, 3, 3])
    values = np.array([1.0, 3.0, 4.0, 6.0, 6.0, 9.0])
    got = vertex_errors(step_vertex, values, 6)
    np.testing.assert_allclose(got[:4], [2.0, 4.0, 5.5, 7.0])  # vertex 2 interpolated
    assert np.isnan(got[4:]).all()


def test_eq3_weights():
    assert initial_condition_weight(0, 10) == 1.0
    assert initial_condition_weight(5, 10) == 0.5
    assert initial_condition_weight(10, 10) == 0.0
    assert initial_condition_weight(3, 0) == 0.0


def test_learning_ramp_over_the_blend():
    base = IlcParams(gamma_u=1.0, gamma_l=1.0, gamma_h=0.0, lookahead=2, k_ic=4)
    e = np.full(8, 0.1)
    full = p_update(np.zeros(8), e, np.zeros(8), base)
    got = learn(np.zeros(8), e, np.zeros(8), base)
    np.testing.assert_allclose(got, full * np.array([0, 0.25, 0.5, 0.75, 1, 1, 1, 1]))
    off = IlcParams(gamma_u=1.0, gamma_l=1.0, gamma_h=0.0, lookahead=2, k_ic=4,
                    ic_learning_ramp=False)
    np.testing.assert_allclose(learn(np.zeros(8), e, np.zeros(8), off), full)


BOUND = IlcParams(max_ff_dps=45.0, k_ic=4, lookahead=2)


@pytest.mark.parametrize("law", ["p", "q-filtered", "norm-optimal"])
def test_the_feedforward_bound_holds_at_ramp_and_kept_vertices(law):
    """Issue 14 defect 1: a memory held 111 deg/s with max_ff_dps = 45: the ramp and the kept
    vertices mixed in the previous value unclipped (a memory rescaled to a higher speed, or
    written before the bound was lowered, holds more than the bound)."""
    import dataclasses

    from vtr_cli.control.laws import apply_law
    from vtr_cli.control.lifted import lifted_band
    from vtr_cli.params import ControllerParams

    n = 40
    p = dataclasses.replace(BOUND, law=law)
    previous = np.full(n, math.radians(111.0))
    e = np.full(n, 0.05)
    keep = np.zeros(n, dtype=bool)
    keep[20:25] = True
    v = np.full(n, 0.5)
    band = lifted_band(np.full(n, 0.2), v, np.zeros(n), ControllerParams())
    got = apply_law(previous, e, np.zeros(n), p, keep, np.arange(n) * 0.2, v, band)
    assert np.abs(got).max() <= math.radians(45.0) + 1e-12
    assert np.abs(learn(previous, e, np.zeros(n), p, keep=keep)).max() <= math.radians(45.0)


def test_the_learning_ramp_starts_at_the_trials_first_vertex():
    """Issue 14 defect 4: a log that starts mid-route (at vertex 10) had no ramp at all."""
    base = IlcParams(gamma_u=1.0, gamma_l=1.0, gamma_h=0.0, lookahead=2, k_ic=4)
    e = np.full(20, 0.1)
    e[:10] = np.nan  # never reached
    full = p_update(np.zeros(20), e, np.zeros(20), base)
    got = learn(np.zeros(20), e, np.zeros(20), base, start_vertex=10)
    np.testing.assert_allclose(got[10:16], full[10:16] * np.array([0, 0.25, 0.5, 0.75, 1, 1]))
