import math

import numpy as np
import pytest

from tests.conftest import SMALL_SCENARIO
from vtr_cli.geometry import planar_errors, wrap_angles
from vtr_cli.sim.drive import drive_repeat, drive_teach, start_offset
from vtr_cli.sim.scenario import parse_scenario


def test_teach_cuts_vertices_by_distance_or_rotation():
    sc = parse_scenario(SMALL_SCENARIO.replace("[3.0, 0.3]", "[3.0, 0.6]"))
    v = drive_teach(sc).vertices
    ds = np.diff(v.distance_m)
    dyaw = np.abs(wrap_angles(np.diff(v.yaw_rad)))
    assert v.distance_m[-1] == pytest.approx(9.0, abs=0.3)
    # every vertex was cut by one rule or the other, by the first control step past it
    step = sc.teach_speed_mps / sc.robot.control_rate_hz
    assert np.all((ds[:-1] >= 0.2 - 1e-9) | (dyaw[:-1] >= math.radians(3.5) - 1e-9))
    assert np.all(ds < 0.2 + step + 1e-6)
    assert np.any(ds < 0.15)  # in the bend (6.9 deg per 0.2 m) the rotation rule cuts first


def test_repeat_is_reproducible_and_starts_offset():
    sc = parse_scenario(SMALL_SCENARIO)
    v = drive_teach(sc).vertices
    ff = np.zeros(len(v))
    a = drive_repeat(sc, v, 2, 0.5, ff, sc.controller, sc.ilc)
    b = drive_repeat(sc, v, 2, 0.5, ff, sc.controller, sc.ilc)
    assert a.steps.equals(b.steps)
    assert a.completed and a.interventions == 0
    off = start_offset(sc, 2)
    assert 0.05 <= abs(off) <= 0.1
    assert a.steps["true_lateral_error_m"].iloc[0] == pytest.approx(off, abs=1e-9)
    assert start_offset(sc, 3) != off


def test_leaving_the_corridor_is_an_intervention():
    sc = parse_scenario(SMALL_SCENARIO.replace("start_lateral_offset_m = 0.1",
                                               "start_lateral_offset_m = 0.1\ncorridor_m = 0.05"))
    v = drive_teach(sc).vertices
    # a large wrong feedforward drives the robot off the path
    run = drive_repeat(sc, v, 1, 0.5, np.full(len(v), 0.3), sc.controller, sc.ilc)
    assert run.interventions > 0
    assert (run.steps["status"] == "intervention").sum() == run.interventions
    assert run.steps["true_lateral_error_m"].abs().max() < 0.05 + 0.5 * 0.1 + 0.05


class _BlindOnTheCurve:
    """A localizer that returns the true pose to the nearest vertex, except while the robot
    is on the curve between ``from_m`` and ``to_m`` of the taught path (no fix there)."""

    def __init__(self, vertices, from_m, to_m):
        self.v, self.from_m, self.to_m = vertices, from_m, to_m

    def __call__(self, t_s, st, vertex):
        from types import SimpleNamespace

        d2 = (self.v.x_m - st.x_m) ** 2 + (self.v.y_m - st.y_m) ** 2
        i = int(np.argmin(d2))
        if self.from_m <= self.v.distance_m[i] <= self.to_m:
            return None
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        T = np.array([[c, -s, 0, st.x_m], [s, c, 0, st.y_m], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        return SimpleNamespace(vertex=i, T_vertex_base=np.linalg.solve(self.v.T_map_vertex(i), T),
                               inliers=100)


def test_dead_reckoning_on_a_curve_follows_the_path():
    """Issue 14 defect 2: dead-reckoned, the errors stayed in the last fix's vertex frame and
    the vertex was not advanced: on the 0.3 1/m curve, 0.9 m without a fix showed a spurious
    lateral error of about kappa d^2 / 2 = 0.12 m (and 0.26 rad of heading). Now the odometry
    carries the pose and the errors are to the nearest vertex: the estimate stays within what
    the wheel odometry's errors allow over 0.9 m (3 % of the 0.27 rad turned and 0.2 deg/s of
    gyro bias over 1.8 s: 0.014 rad of heading, so at most 0.9 m x 0.014 = 1.3 cm lateral),
    and the vertex moves on."""
    sc = parse_scenario(SMALL_SCENARIO)
    v = drive_teach(sc).vertices
    blind = _BlindOnTheCurve(v, 4.0, 4.9)
    run = drive_repeat(sc, v, 1, 0.5, np.zeros(len(v)), sc.controller, sc.ilc,
                       localizer=blind, true_vertices=v)
    steps = run.steps
    dr = steps[steps["status"] == "dead-reckoned"]
    assert run.completed and len(dr) >= 15  # 0.9 m at 0.5 m/s: 18 steps
    assert dr["vertex"].nunique() >= 4  # the vertex advanced
    # the error the controller saw against the truth, to the same vertex; that vertex is the
    # true nearest or, where the robot is about half-way between two, its neighbour (vertices
    # on the curve differ by 3.5 deg of heading: the heading to the other would differ by that)
    for row in dr.itertuples():
        i = int(np.argmin((v.x_m - row.true_x_m) ** 2 + (v.y_m - row.true_y_m) ** 2))
        assert abs(row.vertex - i) <= 1
        j = row.vertex
        truth = planar_errors(row.true_x_m, row.true_y_m, row.true_yaw_rad, v.x_m[j], v.y_m[j],
                              v.yaw_rad[j])
        assert abs(row.lateral_error_m - truth.lateral_error_m) < 0.015
        assert abs(row.heading_error_rad - truth.heading_error_rad) < 0.015


def test_the_simulators_odometry_is_the_recorded_one():
    """The dead reckoning's wheel odometry and the recorded /odom share one model and draws."""
    from vtr_cli.sim.drive import WheelOdometry

    sc = parse_scenario(SMALL_SCENARIO)
    a, b = WheelOdometry(sc, 3), WheelOdometry(sc, 4)
    assert (a.scale, a.yaw_scale, a.bias_radps) != (b.scale, b.yaw_scale, b.bias_radps)
    for t in range(11):  # 1 m straight ahead at 1 m/s
        v, w = a.update(0.1 * t, 0.1 * t, 0.0, 0.0)
    assert a.pose[0] == pytest.approx(a.scale * 1.0 * math.cos(a.bias_radps), rel=1e-3)
    assert v == pytest.approx(a.scale) and w == pytest.approx(a.bias_radps)


def test_a_start_without_a_fix_is_dead_reckoned_from_the_routes_start():
    """Issue 15: at dusk the first frames may not localize (experiment 2 at 19:00 against the
    11:00 keyframes). A repeat starts where the route does, so those frames are dead-reckoned
    from vertex 0 by the rule gaps mid-route follow (at most 1 m and 2 s), and the first fix
    takes over; it was lost at its first frame and the whole trial ended there (1 step, 0 %).
    Blind for the first 0.5 m (1 s at 0.5 m/s, within the limits): the trial completes."""
    sc = parse_scenario(SMALL_SCENARIO)
    v = drive_teach(sc).vertices
    run = drive_repeat(sc, v, 1, 0.5, np.zeros(len(v)), sc.controller, sc.ilc,
                       localizer=_BlindOnTheCurve(v, 0.0, 0.5), true_vertices=v)
    steps = run.steps
    assert run.completed and run.interventions == 0
    assert steps["status"].iloc[0] == "dead-reckoned"
    assert (steps["status"] == "dead-reckoned").sum() >= 8  # 0.5 m at 0.5 m/s: 10 steps
    assert (steps["status"] == "lost").sum() == 0
