import math

import numpy as np
import pytest

from vtr_cli.geometry import (
    NearestVertexTracker,
    PoseSeries,
    T_from,
    T_from_rotvec,
    T_planar,
    compose_planar,
    heading_rate_per_m,
    invert,
    planar,
    planar_errors,
    pose_from,
    project_to_vertex,
    quat_from_matrix,
    quat_from_yaw,
    relative_planar,
    rotation_angle,
    rotation_from_quat,
    rotation_from_rotvec,
    rotation_from_rpy,
    rotation_z,
    rotvec_from_rotation,
    wrap_angle,
    yaw_from_quat,
    yaw_of,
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


# --- SO(3) / SE(3): against scipy's rotations, OpenCV and rotations known by hand. Bounds:
# float64's eps is 2.2e-16; a value of order 1 through a handful of operations is within
# EPS_OPS = 1e-14 of the exact one (a few dozen ulps), far below any physical effect.

EPS_OPS = 1e-14


def _random_rotations(n: int, seed: int = 3) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.random(n, random_state=seed).as_matrix()


def _random_pose(rng) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return T_from(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-50, 50, 3))


def test_rotations_about_the_axes_are_the_right_handed_ones():
    """90 deg about z takes x to y, about x takes y to z, about y takes z to x (REP 103)."""
    s = math.sqrt(0.5)
    R = rotation_from_quat(0.0, 0.0, s, s)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=EPS_OPS)
    np.testing.assert_allclose(rotation_from_quat(s, 0.0, 0.0, s) @ [0, 1, 0], [0, 0, 1],
                               atol=EPS_OPS)
    np.testing.assert_allclose(rotation_from_quat(0.0, s, 0.0, s) @ [0, 0, 1], [1, 0, 0],
                               atol=EPS_OPS)
    np.testing.assert_allclose(rotation_z(0.3), rotation_from_quat(*quat_from_yaw(0.3)),
                               atol=EPS_OPS)


def test_a_quaternion_is_normalised_and_a_zero_one_refused():
    np.testing.assert_allclose(rotation_from_quat(0.0, 0.0, 2.0, 2.0),
                               rotation_from_quat(0.0, 0.0, 0.5, 0.5), atol=EPS_OPS)
    with pytest.raises(ValueError):
        rotation_from_quat(0.0, 0.0, 0.0, 0.0)


def test_quaternion_matrix_round_trip_and_sign():
    """Matrix -> quaternion -> matrix gives the matrix back, and of the two quaternions of a
    rotation the one with qw >= 0 (so that one rotation is written one way), also near
    180 deg where a trace-first method takes another branch."""
    near_half_turn = [rotation_from_rotvec(np.array(axis) / np.linalg.norm(axis) * angle)
                      for axis in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 2, -3])
                      for angle in (2.2, 3.0, math.pi - 1e-9)]
    for R in [*_random_rotations(200), *near_half_turn]:
        q = quat_from_matrix(R)
        assert q[3] >= 0.0
        assert math.sqrt(sum(c * c for c in q)) == pytest.approx(1.0, abs=EPS_OPS)
        np.testing.assert_allclose(rotation_from_quat(*q), R, atol=EPS_OPS)


def test_yaw_of_a_quaternion_and_of_a_matrix_agree():
    for R in _random_rotations(100, seed=4):
        assert float(yaw_from_quat(*quat_from_matrix(R))) == pytest.approx(yaw_of(R),
                                                                           abs=EPS_OPS)


def test_rotation_vectors_agree_with_opencv():
    """OpenCV's ``rvec`` (solvePnP's output) converted both ways, against scipy's."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(6)
    for rv in [*rng.normal(0, 1.0, (50, 3)), np.zeros(3)]:
        R = rotation_from_rotvec(rv)
        np.testing.assert_allclose(R, Rotation.from_rotvec(rv).as_matrix(), atol=EPS_OPS)
        np.testing.assert_allclose(rotation_from_rotvec(rotvec_from_rotation(R)), R,
                                   atol=EPS_OPS)
    # OpenCV takes a rotation whose sine is below 1e-5 for none: a tiny one comes back within
    # that
    tiny = rotation_from_rotvec([1e-9, 0.0, 0.0])
    assert np.abs(rotvec_from_rotation(tiny)).max() <= 1e-5
    T = T_from_rotvec(np.array([0.0, 0.0, math.pi / 2]), np.array([[1.0], [2.0], [3.0]]))
    np.testing.assert_allclose(T @ [1, 0, 0, 1], [1, 3, 3, 1], atol=EPS_OPS)


def test_rotation_angle_of_known_rotations():
    """arccos of the trace is ill-conditioned near 0 (a derivative of 1/sin): at 1e-4 rad the
    float64 trace keeps the angle to ~1e-12 rad."""
    for angle in (0.0, 1e-4, 0.5, 2.0, math.pi):
        assert rotation_angle(rotation_from_rotvec([0.0, angle, 0.0])) == pytest.approx(
            angle, abs=1e-7 if angle in (0.0, math.pi) else 1e-11)


def test_roll_pitch_yaw_is_the_devkits_rz_ry_rx():
    """KITTI's convertOxtsToPose builds R = Rz(yaw) Ry(pitch) Rx(roll) by hand."""
    rng = np.random.default_rng(7)
    for roll, pitch, yaw in rng.uniform(-3.0, 3.0, (50, 3)):
        cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                                  math.sin(pitch), math.cos(yaw), math.sin(yaw))
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        np.testing.assert_allclose(rotation_from_rpy(roll, pitch, yaw), Rz @ Ry @ Rx,
                                   atol=EPS_OPS)


def test_invert_is_the_inverse_of_a_rigid_pose():
    """Translations to 50 m: the products are exact to 50 * EPS_OPS."""
    rng = np.random.default_rng(8)
    for _ in range(50):
        T = _random_pose(rng)
        np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=50 * EPS_OPS)
        np.testing.assert_allclose(invert(T), np.linalg.inv(T), atol=50 * EPS_OPS)
        np.testing.assert_allclose(pose_from(T[:3, 3], quat_from_matrix(T[:3, :3])), T,
                                   atol=50 * EPS_OPS)


# --- SE(2) ---


def test_compose_and_relative_planar_are_inverse():
    a, b = (1.0, 2.0, 0.7), (1.5, 2.9, -0.4)
    assert compose_planar(a, relative_planar(a, b)) == pytest.approx(b, abs=EPS_OPS)
    # 1 m forward from a pose facing +y
    assert compose_planar((0.0, 0.0, math.pi / 2), (1.0, 0.0, 0.0)) == pytest.approx(
        (0, 1, math.pi / 2), abs=EPS_OPS)
    # the yaw wraps to (-pi, pi]
    assert compose_planar((0.0, 0.0, 3.0), (0.0, 0.0, 0.5))[2] == pytest.approx(
        3.5 - 2 * math.pi, abs=EPS_OPS)


def test_planar_poses_are_se3_poses_on_the_ground():
    """SE(2) in SE(3): composing and relating planar poses is the product of their 4x4s."""
    rng = np.random.default_rng(9)
    for _ in range(50):
        a = (*rng.uniform(-50, 50, 2), rng.uniform(-math.pi, math.pi))
        m = (*rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi))
        assert planar(T_planar(a)) == pytest.approx(a, abs=50 * EPS_OPS)
        assert compose_planar(a, m) == pytest.approx(
            planar(T_planar(a) @ T_planar(m)), abs=50 * EPS_OPS)
        assert relative_planar(a, m) == pytest.approx(
            planar(invert(T_planar(a)) @ T_planar(m)), abs=50 * EPS_OPS)
    assert T_planar((1.0, 2.0, 0.0), z_m=0.5)[2, 3] == 0.5


# --- interpolation of a pose series ---

T0_NS = 1_700_000_000_000_000_000  # a ROS stamp: ns since 1970, beyond float64's integers


def test_series_interpolates_rotation_at_constant_rate():
    """Between yaw 0 and 1 rad a quarter of the way in time is a quarter of the turn (slerp:
    a linear blend of quaternions would give 0.246 rad) and of the way in position."""
    series = PoseSeries([T0_NS, T0_NS + 100_000_000],
                        [np.eye(4), T_from(rotation_z(1.0), (4.0, 0.0, 0.0))])
    T = series.at(T0_NS + 25_000_000)
    assert yaw_of(T) == pytest.approx(0.25, abs=EPS_OPS)
    np.testing.assert_allclose(T[:3, 3], [1.0, 0.0, 0.0], atol=EPS_OPS)
    # a turn through +-pi takes the shorter way round
    series = PoseSeries([T0_NS, T0_NS + 10], [T_planar((0, 0, 3.0)), T_planar((0, 0, -3.0))])
    assert abs(yaw_of(series.at(T0_NS + 5))) == pytest.approx(math.pi, abs=EPS_OPS)


def test_series_at_its_stamps_holds_its_poses_and_clamps_outside():
    """At 1 ns past a stamp 1.7e18 ns since 1970 the pose moves by 1e-8 of a 100 ms step
    (times are taken relative to the first: float64 holds such stamps only to 256 ns)."""
    rng = np.random.default_rng(10)
    poses = [_random_pose(rng) for _ in range(5)]
    stamps = T0_NS + np.arange(5) * 100_000_000
    series = PoseSeries(stamps, poses)
    for t, T in zip(stamps, poses, strict=True):
        np.testing.assert_allclose(series.at(int(t)), T, atol=100 * EPS_OPS)
    np.testing.assert_allclose(series.at(T0_NS - 10**9), poses[0], atol=100 * EPS_OPS)
    np.testing.assert_allclose(series.at(int(stamps[-1]) + 10**9), poses[-1],
                               atol=100 * EPS_OPS)
    step = np.abs(poses[1][:3, 3] - poses[0][:3, 3]).max()
    moved = np.abs(series.at(T0_NS + 1)[:3, 3] - poses[0][:3, 3]).max()
    assert 0.0 < moved <= 1.01e-8 * step
    both = series.at_all(stamps[1:3] + 7)
    for T, t in zip(both, stamps[1:3] + 7, strict=True):
        np.testing.assert_array_equal(T, series.at(int(t)))
    assert series.inside(int(stamps[2])) and not series.inside(int(stamps[-1]) + 1)


def test_series_orders_its_poses_and_keeps_the_first_of_a_stamp():
    a, b, c = T_planar((0, 0, 0)), T_planar((1, 0, 0)), T_planar((9, 9, 1))
    series = PoseSeries([20, 10, 10], [b, a, c])
    assert len(series) == 2
    np.testing.assert_allclose(series.at(15)[:3, 3], [0.5, 0, 0], atol=EPS_OPS)
    with pytest.raises(ValueError):
        PoseSeries([1, 2], [a])
