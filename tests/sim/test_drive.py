import math

import numpy as np
import pytest

from tests.helpers.scenarios import SMALL_SCENARIO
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

    def __call__(self, t_s, st, vertex, **gate):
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


class _BlindUntil(_BlindOnTheCurve):
    """The true pose, but none before ``t_s`` seconds (the first frames at dusk)."""

    def __init__(self, vertices, t_s):
        super().__init__(vertices, -1.0, -1.0)
        self.t_s = t_s

    def __call__(self, t_s, st, vertex, **gate):
        return None if t_s < self.t_s else super().__call__(t_s, st, vertex)


def test_a_robot_without_a_fix_since_its_start_waits_for_one_claiming_no_pose():
    """Issue 15's start without a fix, left alone: the robot starts up to 0.1 m off vertex 0,
    and dead-reckoned from vertex 0 it claimed to be on the path (trials 1-3 of this scenario,
    blind for the first 0.5 m: estimated lateral errors of at most 0.5 mm for 16 steps while
    truly 53-81 mm off). A robot that does not know where it is claims no pose: blind for the
    first second, it stands where it was put, its steps lost (errors NaN, nothing commanded
    or learned), and its first fix shows the true start offset; the trial then completes."""
    sc = parse_scenario(SMALL_SCENARIO)
    v = drive_teach(sc).vertices
    run = drive_repeat(sc, v, 1, 0.5, np.zeros(len(v)), sc.controller, sc.ilc,
                       localizer=_BlindUntil(v, 1.0), true_vertices=v)
    steps = run.steps
    first = int(np.flatnonzero(steps["status"] == "localized")[0])
    assert first == round(1.0 * sc.robot.control_rate_hz)  # the blind second's steps
    before = steps.iloc[:first]
    assert set(before["status"]) == {"lost"} and before["lateral_error_m"].isna().all()
    assert (before[["omega_cmd_radps", "speed_cmd_mps"]] == 0.0).all().all()
    xy = steps[["true_x_m", "true_y_m"]].to_numpy()[:first + 1]
    assert np.abs(xy - xy[0]).max() == 0.0  # put down at rest, it did not move
    assert steps["lateral_error_m"].iloc[first] == pytest.approx(run.start_lateral_offset_m,
                                                                 abs=1e-9)
    assert run.completed and run.interventions == 0


class _PushedOff(_BlindOnTheCurve):
    """The true pose, but 1 m to its right from 2 s until an operator puts the robot back
    (the controller steers it off the path), then none for 0.5 s after the placement's own
    fix: the wheel odometry carries that fix."""

    def __init__(self, vertices):
        super().__init__(vertices, -1.0, -1.0)
        self.placed_s, self.last = None, None

    def __call__(self, t_s, st, vertex, **gate):
        if self.last is not None and math.hypot(st.x_m - self.last[0], st.y_m - self.last[1]) \
                > 0.2:  # moved by hand
            self.placed_s = t_s
        self.last = (st.x_m, st.y_m)
        r = super().__call__(t_s, st, vertex)
        if self.placed_s is not None:
            return None if self.placed_s < t_s <= self.placed_s + 0.5 else r
        if t_s >= 2.0:  # 1 m to the right: the base seen 1 m left of where it is
            shift = np.eye(4)
            shift[1, 3] = 1.0
            r.T_vertex_base = r.T_vertex_base @ shift
        return r


def test_a_placement_is_no_motion_to_the_dead_reckoning():
    """Issue 15's intervention, left alone: the robot is put back on the path by hand, and
    the wheel odometry counted the 0.48 m jump as travel, so the steps dead-reckoned from the
    placement's fix were off by up to 0.12 m of lateral error (truly on the path). The
    odometry measures from the placement: they stay within what its errors allow over the
    0.5 s (0.25 m at 0.5 m/s: 1.5 % of scale, 4 mm, and 0.2 deg/s of gyro bias)."""
    sc = parse_scenario(SMALL_SCENARIO)
    v = drive_teach(sc).vertices
    run = drive_repeat(sc, v, 1, 0.5, np.zeros(len(v)), sc.controller, sc.ilc,
                       localizer=_PushedOff(v), true_vertices=v)
    steps = run.steps
    assert run.interventions == 1 and run.completed
    k = int(np.flatnonzero(steps["status"] == "intervention")[0])
    dr = steps.iloc[k + 1:k + 6]
    assert set(dr["status"]) == {"dead-reckoned"}
    off = (dr["lateral_error_m"] - dr["true_lateral_error_m"]).abs().max()
    assert off < 0.01, off


def test_a_placement_moves_the_wheel_odometry_by_nothing():
    from vtr_cli.sim.drive import WheelOdometry

    sc = parse_scenario(SMALL_SCENARIO)
    odo = WheelOdometry(sc, 1)
    odo.update(0.0, 0.0, 0.0, 0.0)
    odo.update(0.1, 0.1, 0.0, 0.0)
    before = odo.pose
    odo.place(0.1, 5.0, 2.0, 1.0)  # put down 5 m away, turned by 1 rad
    odo.update(0.2, 5.0 + 0.1 * math.cos(1.0), 2.0 + 0.1 * math.sin(1.0), 1.0)
    assert math.dist(before[:2], odo.pose[:2]) == pytest.approx(0.1 * odo.scale, rel=1e-9)
    assert odo.pose[2] - before[2] == pytest.approx(odo.bias_radps * 0.1, abs=1e-12)
