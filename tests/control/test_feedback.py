import itertools
import math

import numpy as np
import pytest

from vtr_cli.control.feedback import closed_loop_matrix, feedback_yaw_rate, is_stable


def test_feedback_law_hand_computed():
    # omega = (-g1 eL - g2 v sin eH) / (v cos eH)
    g1, g2, v, e_l, e_h = 0.3, 1.0, 0.5, 0.2, 0.1
    expected = (-g1 * e_l - g2 * v * math.sin(e_h)) / (v * math.cos(e_h))
    assert feedback_yaw_rate(e_l, e_h, v, g1, g2) == pytest.approx(expected)
    # left of the path and yawed left: steer right
    assert feedback_yaw_rate(0.1, 0.05, 0.35, g1, g2) < 0.0
    assert feedback_yaw_rate(-0.1, -0.05, 0.35, g1, g2) > 0.0


def test_eq1_matrix_and_stability_for_positive_gains():
    a = closed_loop_matrix(0.1, 0.3, 1.0)
    np.testing.assert_allclose(a, [[1.0, 0.1], [-0.03, 0.9]])
    # positive gains are stable while the step is short against them (det A = 1 - dt g2 + dt^2 g1)
    for g1, g2 in itertools.product([0.05, 0.3, 1.0, 3.0], [0.5, 1.0, 2.5, 5.0]):
        assert is_stable(0.1, g1, g2), (g1, g2)
    assert not is_stable(0.1, 0.3, -0.5)
    assert not is_stable(0.1, 3.0, 0.2)  # dt g1 > g2: the sampled loop is too slow for g1


def test_nonlinear_error_dynamics_converge():
    """The unicycle error dynamics of section IV-A under omega_fb go to zero from a large error."""
    dt, v, g1, g2 = 0.1, 0.35, 0.3, 1.0
    e_l, e_h = 0.5, 0.3
    for _ in range(1200):
        w = feedback_yaw_rate(e_l, e_h, v, g1, g2)
        e_l, e_h = e_l + dt * v * math.sin(e_h), e_h + dt * w
    assert abs(e_l) < 1e-3 and abs(e_h) < 1e-3
