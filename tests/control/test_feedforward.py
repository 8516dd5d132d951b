"""The speed schedule of the feedforward: learned at one speed, applied at another."""

import math

import numpy as np
import pytest

from tests.helpers.paths import EXP2
from vtr_cli.control.feedforward import rescale_feedforward
from vtr_cli.sim.robot import Robot
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import load_scenario
from vtr_cli.sim.terrain import Terrain


def steady_curvature(robot_params, speed_mps: float, omega_cmd_radps: float) -> float:
    """The curvature (1/m) the simulated robot settles to under a constant command."""
    robot = Robot(robot_params, Terrain(build_route([(10.0, 0.0)]), []))
    for _ in range(200):
        st = robot.step(speed_mps, omega_cmd_radps)
    return st.yaw_rate_radps / st.speed_mps


@pytest.mark.parametrize("curvature_ff", [True, False])
def test_rescaled_feedforward_keeps_the_turn_the_robot_drives(curvature_ff):
    """A feedforward that makes the understeering robot drive a 0.3 1/m turn at 0.5 m/s makes
    it drive the same turn at 1.0 m/s once rescaled; held as a yaw rate it falls short (by 37 %
    with the curvature fed forward, 62 % without)."""
    robot = load_scenario(EXP2).robot  # the understeering six-wheeler of experiment 2
    kappa = 0.3
    nominal = kappa if curvature_ff else 0.0  # the controller's own curvature command

    def gain(v):
        return robot.yaw_gain / (1.0 + robot.understeer * v * v)

    v0, v1 = 0.5, 1.0
    u0 = kappa * v0 / gain(v0) - nominal * v0  # learned: exactly the turn at v0
    assert steady_curvature(robot, v0, nominal * v0 + u0) == pytest.approx(kappa, rel=1e-3)
    u1 = float(rescale_feedforward(np.array([u0]), np.array([v0]), np.array([v1]),
                                   np.array([nominal]), robot.understeer)[0])
    assert steady_curvature(robot, v1, nominal * v1 + u1) == pytest.approx(kappa, rel=1e-3)
    held = steady_curvature(robot, v1, nominal * v1 + u0)
    assert held < 0.9 * kappa


def test_rescale_is_identity_at_the_same_speed_and_invertible():
    rng = np.random.default_rng(3)
    u = rng.normal(0.0, 0.2, 50)
    kappa = rng.normal(0.0, 0.3, 50)
    v0 = rng.uniform(0.2, 1.2, 50)
    v1 = rng.uniform(0.2, 1.2, 50)
    np.testing.assert_allclose(rescale_feedforward(u, v0, v0, kappa, 0.5), u, atol=1e-12)
    there = rescale_feedforward(u, v0, v1, kappa, 0.5)
    np.testing.assert_allclose(rescale_feedforward(there, v1, v0, kappa, 0.5), u, atol=1e-12)
    # no understeer, no curvature: a feedforward proportional to speed
    np.testing.assert_allclose(rescale_feedforward(u, v0, v1, 0.0, 0.0), u * v1 / v0)


def test_unknown_or_standstill_speeds_apply_the_feedforward_as_is():
    u = np.array([0.1, 0.2, 0.3, 0.4])
    v0 = np.array([math.nan, 0.02, 0.5, 0.5])
    v1 = np.array([1.0, 1.0, math.nan, 0.0])
    np.testing.assert_array_equal(rescale_feedforward(u, v0, v1, np.zeros(4), 0.5), u)
