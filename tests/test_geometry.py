import math

import numpy as np
import pytest

from vtr_cli.geometry import (
    NearestVertexTracker,
    heading_rate_per_m,
    planar_errors,
    project_to_vertex,
    quat_from_yaw,
    rotation_from_quat,
    wrap_angle,
    yaw_from_quat,
)


def test_wrap_angle_range():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(1.5 * math.pi) == pytest.approx(-0.5 * math.pi)
    assert wrap_angle(-0.25) == pytest.approx(-0.25)


def test_planar_errors_in_vertex_frame():
    # vertex at the origin facing +x; robot ahead, right of the path, yawed right
    e = planar_errors(0.5, -0.2, -0.3, 0.0, 0.0, 0.0)
    assert (e.longitudinal_error_m, e.lateral_error_m, e.heading_error_rad) == pytest.approx(
        (0.5, -0.2, -0.3))
    # vertex facing +y: a robot at x = -0.3 is on the path's left
    e = planar_errors(-0.3, 0.0, math.pi / 2, 0.0, 0.0, math.pi / 2)
    assert e.longitudinal_error_m == pytest.approx(0.0, abs=1e-12)
    assert e.lateral_error_m == pytest.approx(0.3)
    # heading error wraps across +-pi
    e = planar_errors(0.0, 0.0, -3.1, 0.0, 0.0, 3.1)
    assert e.heading_error_rad == pytest.approx(2 * math.pi - 6.2)


def test_project_to_vertex_on_pitched_vertex():
    """A vertex pitched nose-down by 10 deg (about its y axis, REP 103) at (1, 2, 0.5), and a
    level robot 1 m ahead of it in the world, 0.3 m to its left, yawed 0.2 rad: worked out by
    hand, the offset (1, 0.3, 0) in the vertex frame is (cos p, 0.3, sin p) and the robot's x
    axis (cos 0.2, sin 0.2, 0) is (cos p cos 0.2, sin 0.2, sin p cos 0.2)."""
    p = math.radians(10.0)
    T_map_vertex = np.eye(4)
    T_map_vertex[:3, :3] = [[math.cos(p), 0, math.sin(p)], [0, 1, 0],
                            [-math.sin(p), 0, math.cos(p)]]
    T_map_vertex[:3, 3] = [1.0, 2.0, 0.5]
    T_map_robot = np.eye(4)
    T_map_robot[:3, :3] = [[math.cos(0.2), -math.sin(0.2), 0], [math.sin(0.2), math.cos(0.2), 0],
                           [0, 0, 1]]
    T_map_robot[:3, 3] = [2.0, 2.3, 0.5]
    e = project_to_vertex(T_map_vertex, T_map_robot)
    assert e.longitudinal_error_m == pytest.approx(math.cos(p))
    assert e.lateral_error_m == pytest.approx(0.3)
    assert e.heading_error_rad == pytest.approx(
        math.atan2(math.sin(0.2), math.cos(p) * math.cos(0.2)))


def test_quaternion_yaw_round_trip():
    for yaw in (-3.0, -0.5, 0.0, 1.0, 3.1):
        q = quat_from_yaw(yaw)
        assert float(yaw_from_quat(*q)) == pytest.approx(yaw)
        r = rotation_from_quat(*q)
        assert r[0, 0] == pytest.approx(math.cos(yaw))
        assert r[1, 0] == pytest.approx(math.sin(yaw))


def test_tracker_follows_and_catches_up_past_its_window():
    xs = np.arange(0.0, 100.0, 0.2)
    tracker = NearestVertexTracker(xs, np.zeros_like(xs), behind=3, ahead=5)
    assert tracker.update(0.05, 0.0) == 0
    assert tracker.update(0.31, 0.1) == 2
    assert tracker.update(10.01, 0.0) == 50  # 48 vertices ahead, far beyond the window
    assert tracker.update(9.61, 0.0) == 48  # a little back
    assert tracker.update(500.0, 0.0) == xs.size - 1


def test_a_path_of_one_vertex_has_no_curvature():
    assert heading_rate_per_m(np.array([0.0]), np.array([0.3])).tolist() == [0.0]


def _window_fit(s, yaw, i, half_window_m=0.5):
    """The least-squares slope of yaw over vertex i's window, fitted about vertex i itself."""
    n = s.size
    lo = min(int(np.searchsorted(s, s[i] - half_window_m, side="left")), max(i - 1, 0))
    hi = max(int(np.searchsorted(s, s[i] + half_window_m, side="right")) - 1, min(i + 1, n - 1))
    return np.polyfit(s[lo:hi + 1] - s[i], yaw[lo:hi + 1] - yaw[i], 1)[0]


@pytest.mark.parametrize("length_m", [10e3, 100e3])
def test_curvature_is_local_on_long_routes(length_m):
    """Issue 14 defect 9: window sums taken as differences of route-long cumulative sums lose
    the curvature on long routes (35 % of a typical curvature at 30 km, 44 1/m at 100 km).
    Against a per-window fit about the vertex itself, on a hand-driven-like path (uneven
    spacing, a wiggly yaw), the curvature must agree to 1e-9 1/m: float64 on local sums."""
    rng = np.random.default_rng(5)
    n = int(length_m / 0.2)
    s = np.cumsum(rng.uniform(0.15, 0.25, n))
    yaw = 0.2 * np.sin(s / 7.0) + 0.01 * rng.standard_normal(n)
    kappa = heading_rate_per_m(s, yaw)
    assert np.isfinite(kappa).all()
    for i in np.r_[0, 1, n - 1, rng.integers(0, n, 200)]:
        assert kappa[i] == pytest.approx(_window_fit(s, yaw, i), abs=1e-9)


def test_curvature_of_a_curving_path_matches_its_design():
    """A path whose curvature changes (a clothoid-like ramp, kappa = 0.02 s) is not an exactly
    linear yaw: the window fit of a quadratic yaw is exact at the window's centre."""
    s = np.arange(0.0, 50.0, 0.2)
    yaw = 0.01 * s ** 2
    kappa = heading_rate_per_m(s, yaw)
    np.testing.assert_allclose(kappa[5:-5], 0.02 * s[5:-5], atol=1e-9)
