"""Experiment 1 at 1.0 m/s is beyond what its robot can do, whatever the learning law.

On the side-slope (15 deg, loose sand, from 10.5 to 14.5 m at full slope) the ground yaws the
robot downhill, to the right, at ``slope_yaw_per_m * sin(slope) * v (1 + v)``: 50.7 deg/s at
the 0.9 m/s the sand leaves of 1.0 m/s (59 deg/s at a full 1.0 m/s). The route bends right
there at 0.15 1/m (7.7 deg/s), so to stay on it the robot must turn LEFT at 43 deg/s. The most it
can: its command saturates at ``max_yaw_rate_dps`` = 60 deg/s (``Robot.step`` clips it before
the delay, as the robot's own limit; the controller clips at the same), and it turns
``yaw_gain * sand yaw_gain / (1 + understeer v^2)`` = 0.9 x 0.6 / 1.405 = 0.384 of it: 23.1
deg/s. The command that would be needed, 112 deg/s, is the 111 deg/s issue 14 found in a memory
(defect 1). So this is the plant's limit (the command's saturation times the turning efficiency
on sand), not the controller's: no feedforward within the robot's limits can cancel it.

From a heading deficit to a lateral error (a bound, not a simulation of one law): with the
path-relative heading eH falling at at least ``c(phi0) > 0`` while |eH| <= phi0, eH crosses that
band at most once and downwards, in at most ``2 phi0 / c`` seconds; before it the lateral error
grows, after it it falls, each at at least ``v sin(phi0) - slip``. Over the stretch's duration T
one of the two phases lasts at least ``(T - 2 phi0 / c) / 2``, and moves the lateral error by
more than the corridor's width ``2 delta`` allows unless
``(v sin phi0 - slip) (T - 2 phi0 / c) / 4 <= delta``. Every rate in it is measured here on the
simulated robot itself (``Robot``), held at its full left command on the slope.
"""

import math

import numpy as np
import pytest

from tests.helpers.paths import EXP1
from vtr_cli.sim.drive import drive_teach, trial_zones
from vtr_cli.sim.robot import Robot, RobotState
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import load_scenario
from vtr_cli.sim.terrain import Terrain

GOAL_M = 0.10  # issue 14: every law's past-blend maximum lateral error at 1.0 m/s
HEADINGS_DEG = np.arange(-60.0, 60.5, 1.0)
SETTLE_STEPS = 40  # 4 s at 10 Hz: > 13 time constants of the 0.3 s yaw lag, the speed settled


def _held_at_full_left(robot_params, terrain, x, y, yaw, v_cmd):
    """The robot's yaw rate (rad/s), speed (m/s) and sideways (left-axis) speed at a pose, with
    its command held at +max_yaw_rate_dps long enough for its lag and speed to settle: the pose
    is put back every step (a treadmill), the robot's internal state goes on."""
    robot = Robot(robot_params, terrain, RobotState(x, y, yaw, v_cmd, 0.0))
    w = math.radians(robot_params.max_yaw_rate_dps)
    for _ in range(SETTLE_STEPS):
        robot.state.x_m, robot.state.y_m, robot.state.yaw_rad = x, y, yaw
        robot.step(v_cmd, w)
    robot.state.x_m, robot.state.y_m, robot.state.yaw_rad = x, y, yaw
    st = robot.step(v_cmd, w)
    dt = robot.dt_s
    dyaw = math.remainder(st.yaw_rad - yaw, math.tau) / dt
    dx, dy = st.x_m - x, st.y_m - y
    mid = yaw + 0.5 * dyaw * dt
    sideways = (-math.sin(mid) * dx + math.cos(mid) * dy) / dt
    return dyaw, st.speed_mps, sideways


def _stretch(scenario, vertices):
    """The taught vertices where the slope is full (its sine and the sand's grip at their
    extremes), with the terrain of trial 1."""
    slope = next(z for z in scenario.zones if z.kind == "side-slope")
    terrain = Terrain(build_route(scenario.segments), trial_zones(scenario, 1))
    full = math.sin(math.radians(abs(slope.slope_deg))) * (1.0 - 1e-9)
    on = [i for i in range(len(vertices))
          if math.hypot(*_downhill(terrain.at(vertices.x_m[i], vertices.y_m[i]))) >= full]
    return terrain, np.arange(on[0], on[-1] + 1)


def _downhill(effect):
    return effect.downhill_x, effect.downhill_y


def _rates(scenario, vertices, v_cmd):
    """Per heading error (deg) to the taught path: the largest path-relative heading rate
    (rad/s) the robot can reach anywhere on the full slope, its slowest and fastest speed
    there, its largest downhill slip (m/s)."""
    terrain, stretch = _stretch(scenario, vertices)
    best = np.full(HEADINGS_DEG.size, -np.inf)
    v_lo, v_hi, slip = np.inf, 0.0, 0.0
    for i in stretch[::max(1, stretch.size // 8)]:
        kappa = float(vertices.curvature_per_m[i])
        for k, eh in enumerate(np.radians(HEADINGS_DEG)):
            r, v, side = _held_at_full_left(scenario.robot, terrain, vertices.x_m[i],
                                            vertices.y_m[i], vertices.yaw_rad[i] + eh, v_cmd)
            # eH' = yaw rate - kappa s', s' = v cos eH / (1 - kappa eL) <= v / (1 - |kappa| d)
            path_rate = max(0.0, -kappa) * v / (1.0 - abs(kappa) * GOAL_M)
            best[k] = max(best[k], r + path_rate)
            v_lo, v_hi, slip = min(v_lo, v), max(v_hi, v), max(slip, -side)
    return best, v_lo, v_hi, slip


def test_experiment_1_at_one_metre_per_second_is_beyond_the_robot():
    sc = load_scenario(EXP1)
    taught = drive_teach(sc).vertices
    rate, v_lo, v_hi, slip = _rates(sc, taught, 1.0)
    # the claim in numbers: at no heading within 40 deg of the path can the robot hold it
    assert rate[np.abs(HEADINGS_DEG) <= 40.0].max() < 0.0
    assert math.degrees(-rate[HEADINGS_DEG == 0.0][0]) > 15.0  # ~19 deg/s short at eH = 0

    _, stretch = _stretch(sc, taught)
    length = float(taught.distance_m[stretch[-1]] - taught.distance_m[stretch[0]])
    kappa = float(np.abs(taught.curvature_per_m[stretch]).max())
    duration = length * (1.0 - kappa * GOAL_M) / v_hi  # at the fastest it can cross it
    bounds = []
    for phi0 in range(5, 41):
        c = -rate[np.abs(HEADINGS_DEG) <= phi0].max()  # the slowest fall of eH in the band
        assert c > 0.0
        rise = v_lo * math.sin(math.radians(phi0)) - slip
        bounds.append(rise * max(duration - 2.0 * math.radians(phi0) / c, 0.0) / 4.0)
    # within 0.10 m of the taught path all along the full slope is impossible for any command
    # (0.115 m measured, from the 3.7 m of full slope alone: the ramps either side add to it)
    assert max(bounds) > GOAL_M


@pytest.mark.parametrize("v_cmd", [0.35, 0.6])
def test_at_the_experiments_own_speeds_the_robot_can_hold_the_slope(v_cmd):
    """The same measurement is no bound where the robot can out-turn the slope: at the
    paper's 0.35 m/s and at 0.6 m/s its full left command holds any heading within 20 deg
    of the path."""
    sc = load_scenario(EXP1)
    rate, *_ = _rates(sc, drive_teach(sc).vertices, v_cmd)
    assert rate[np.abs(HEADINGS_DEG) <= 20.0].min() > 0.0
