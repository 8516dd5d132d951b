"""vtr's one module of pose math: angles, rotations (matrices, quaternions, rotation vectors,
roll-pitch-yaw), SE(3) poses (4x4) and SE(2) planar poses (x_m, y_m, yaw_rad), pose series
interpolated in time, and the projection of a robot pose onto a taught path.

Frames follow ROS REP 103: x forward, y left, z up; yaw is positive counter-clockwise seen from
above. A vertex pose ``T_map_vertex`` places vertex frame axes in the map frame. Path-tracking
errors are the robot pose expressed in the nearest vertex's frame, projected into that vertex's
x-y plane (paper Fig. 4):

- ``longitudinal_error_m``: along the vertex x axis (positive = robot ahead of the vertex),
- ``lateral_error_m``: along the vertex y axis (positive = robot left of the path),
- ``heading_error_rad``: robot yaw minus vertex yaw, wrapped to (-pi, pi].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi] (radians)."""
    wrapped = math.remainder(angle_rad, math.tau)
    return math.pi if wrapped == -math.pi else wrapped


def wrap_angles(angles_rad: np.ndarray) -> np.ndarray:
    """Vectorised :func:`wrap_angle`."""
    wrapped = np.remainder(np.asarray(angles_rad, dtype=float) + math.pi, math.tau) - math.pi
    return np.where(wrapped == -math.pi, math.pi, wrapped)


@dataclass(frozen=True)
class PathErrors:
    """Errors of a robot pose relative to one vertex (metres, radians)."""

    longitudinal_error_m: float
    lateral_error_m: float
    heading_error_rad: float


def planar_errors(
    x_m: float, y_m: float, yaw_rad: float, vx_m: float, vy_m: float, vyaw_rad: float
) -> PathErrors:
    """Errors of the planar robot pose (x, y, yaw) relative to the vertex pose (vx, vy, vyaw)."""
    return PathErrors(*relative_planar((vx_m, vy_m, vyaw_rad), (x_m, y_m, yaw_rad)))


# --- SO(3) and SE(3): rotations (3x3) and poses (4x4 homogeneous, T_a_b maps b into a) ---


def T_from(R: np.ndarray, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The 4x4 pose of a 3x3 rotation ``R`` and a translation ``t`` (m)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=float).ravel()
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """The inverse of a rigid 4x4 pose (its rotation transposed, not a general inverse)."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def rotation_angle(R: np.ndarray) -> float:
    """The angle (rad, in [0, pi]) of a rotation matrix."""
    return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))


def rotation_from_rotvec(rotvec) -> np.ndarray:
    """The 3x3 rotation of a rotation vector (axis times angle, rad): OpenCV's ``rvec``,
    converted by OpenCV's own Rodrigues, as its PnP solvers do."""
    import cv2

    return cv2.Rodrigues(np.asarray(rotvec, dtype=float).reshape(3, 1))[0]


def rotvec_from_rotation(R: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) of a 3x3 rotation (axis times angle, rad, angle in [0, pi]),
    by OpenCV's Rodrigues (a PnP solver's ``rvec``)."""
    import cv2

    return cv2.Rodrigues(np.asarray(R, dtype=float))[0].ravel()


def T_from_rotvec(rvec, tvec) -> np.ndarray:
    """The 4x4 pose of a rotation vector and a translation (OpenCV's ``rvec``, ``tvec``)."""
    return T_from(rotation_from_rotvec(rvec), tvec)


def rotation_from_quat(qx: float, qy: float, qz: float, qw: float) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (normalised here, so slightly off inputs are fine);
    raises ValueError for a zero one. Written out rather than scipy's ``Rotation``: the two
    differ in the last bit, and the repeat loop's inlier decisions turn a last bit into a
    different trial (the frozen step tables pin this one)."""
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if n == 0.0:
        raise ValueError("zero quaternion")
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (qx, qy, qz, qw) of a 3x3 rotation matrix, qw >= 0 (of the two
    quaternions of a rotation, always the same one). Shepperd's method, written out for the
    reason :func:`rotation_from_quat` gives."""
    R = np.asarray(R, dtype=float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s
    n = math.sqrt(sum(c * c for c in q)) * (1.0 if q[3] >= 0 else -1.0)
    return tuple(float(c / n) for c in q)


def pose_from(xyz, q) -> np.ndarray:
    """4x4 pose from a position (x, y, z) and a quaternion (qx, qy, qz, qw)."""
    return T_from(rotation_from_quat(*q), xyz)


def quat_from_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    """Unit quaternion (qx, qy, qz, qw) of a rotation by ``yaw_rad`` about z."""
    return (0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0))


def yaw_from_quat(qx, qy, qz, qw):
    """Yaw (rotation about z, radians) of quaternions (floats or arrays), ZYX convention."""
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def rotation_z(yaw_rad: float) -> np.ndarray:
    """The 3x3 rotation by ``yaw_rad`` about z."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): roll, pitch and yaw about the fixed x, y and z axes in
    that order (the convention of ROS, KITTI's oxts and most IMUs)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", [roll_rad, pitch_rad, yaw_rad]).as_matrix()


def yaw_of(T: np.ndarray) -> float:
    """The heading (rad) of a 3x3 rotation or 4x4 pose: the angle of its x axis projected into
    the x-y plane of the frame it is expressed in."""
    return math.atan2(T[1, 0], T[0, 0])


class PoseSeries:
    """A time series of 4x4 poses, interpolated: linear in position and along the shorter arc
    at constant rate in rotation (scipy's ``Slerp``) between the two poses around a time, held
    at the first and last pose outside the series. Poses are ordered by stamp; of poses with
    one stamp the first is kept. Built once (O(n)), each look-up is O(log n)."""

    def __init__(self, stamps_ns, poses: list[np.ndarray]):
        from scipy.spatial.transform import Rotation, Slerp

        stamps = np.asarray(stamps_ns, dtype=np.int64).ravel()
        P = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
        if stamps.size == 0 or stamps.size != len(P):
            raise ValueError(f"{stamps.size} stamps for {len(P)} poses; a series needs one "
                             "stamp per pose and at least one pose")
        order = np.argsort(stamps, kind="stable")
        stamps, first = np.unique(stamps[order], return_index=True)
        P = P[order[first]]
        self.stamps_ns = stamps
        self.poses = P
        # times relative to the first: float64 holds ns since 1970 only to 256 ns
        self._slerp = (Slerp((stamps - stamps[0]).astype(float),
                             Rotation.from_matrix(P[:, :3, :3]))
                       if stamps.size > 1 else None)

    def __len__(self) -> int:
        return int(self.stamps_ns.size)

    def inside(self, t_ns: int) -> bool:
        """Whether ``t_ns`` lies within the series' first and last stamp."""
        return bool(self.stamps_ns[0] <= t_ns <= self.stamps_ns[-1])

    def at_all(self, t_ns) -> np.ndarray:
        """The poses (n x 4 x 4) at the times ``t_ns`` (ns)."""
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        t = np.clip(t, self.stamps_ns[0], self.stamps_ns[-1])
        out = np.broadcast_to(np.eye(4), (t.size, 4, 4)).copy()
        if self._slerp is None:
            out[:] = self.poses[0]
            return out
        i = np.clip(np.searchsorted(self.stamps_ns, t), 1, len(self) - 1)
        a, b = self.stamps_ns[i - 1], self.stamps_ns[i]
        w = ((t - a) / (b - a))[:, None]
        out[:, :3, :3] = self._slerp((t - self.stamps_ns[0]).astype(float)).as_matrix()
        out[:, :3, 3] = (1 - w) * self.poses[i - 1, :3, 3] + w * self.poses[i, :3, 3]
        return out

    def at(self, t_ns: int) -> np.ndarray:
        """The 4x4 pose at ``t_ns`` (ns)."""
        return self.at_all(t_ns)[0]


# --- SE(2): planar poses (x_m, y_m, yaw_rad) ---

Pose2 = tuple[float, float, float]


def planar(T: np.ndarray) -> Pose2:
    """The planar pose (x_m, y_m, yaw_rad) of a 4x4 (its x-y translation and :func:`yaw_of`)."""
    return float(T[0, 3]), float(T[1, 3]), yaw_of(T)


def T_planar(pose: Pose2, z_m: float = 0.0) -> np.ndarray:
    """The 4x4 of a planar pose (x_m, y_m, yaw_rad), at height ``z_m``."""
    return T_from(rotation_z(pose[2]), (pose[0], pose[1], z_m))


def compose_planar(pose: Pose2, motion: Pose2) -> Pose2:
    """``pose`` moved on by ``motion`` (dx, dy in the frame of ``pose``, dyaw); the yaw
    wrapped to (-pi, pi]."""
    x, y, yaw = pose
    dx, dy, dyaw = motion
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * dx - s * dy, y + s * dx + c * dy, wrap_angle(yaw + dyaw)


def relative_planar(a: Pose2, b: Pose2) -> Pose2:
    """The motion from planar pose ``a`` to ``b``, in the frame of ``a`` (the inverse of
    :func:`compose_planar`: ``compose_planar(a, relative_planar(a, b)) == b``)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[2] - a[2])


def project_to_vertex(T_map_vertex: np.ndarray, T_map_robot: np.ndarray) -> PathErrors:
    """Errors of a 3D robot pose relative to a 3D vertex pose (both 4x4 homogeneous).

    The robot pose is expressed in the vertex frame, then projected into the vertex x-y plane:
    its translation gives the longitudinal and lateral errors, and the heading error is the angle
    of the robot's x axis in that plane.
    """
    T_vertex_robot = np.linalg.solve(T_map_vertex, T_map_robot)
    heading = yaw_of(T_vertex_robot)
    return PathErrors(float(T_vertex_robot[0, 3]), float(T_vertex_robot[1, 3]), wrap_angle(heading))


class NearestVertexTracker:
    """Finds the vertex nearest a moving position with a windowed search of constant cost.

    The search looks ``behind`` vertices back and ``ahead`` vertices forward of the last answer,
    and keeps stepping forward while the best candidate sits at the window's front edge, so a
    robot that sped past several vertices between calls is still followed. Cost per call does not
    depend on the number of vertices in the path.
    """

    def __init__(self, xs_m: np.ndarray, ys_m: np.ndarray, behind: int = 3, ahead: int = 12):
        self._xs = np.asarray(xs_m, dtype=float)
        self._ys = np.asarray(ys_m, dtype=float)
        if self._xs.size == 0:
            raise ValueError("a path needs at least one vertex")
        self._behind = behind
        self._ahead = ahead
        self.index = 0

    def reset(self, index: int) -> None:
        """Restart the search at ``index`` (e.g. after a relocation of the robot)."""
        self.index = min(max(index, 0), self._xs.size - 1)

    def update(self, x_m: float, y_m: float) -> int:
        """Return the index of the vertex nearest (x, y) near the last answer, and remember it."""
        last = self._xs.size - 1
        lo = max(self.index - self._behind, 0)
        while True:
            hi = min(self.index + self._ahead, last)
            d2 = (self._xs[lo : hi + 1] - x_m) ** 2 + (self._ys[lo : hi + 1] - y_m) ** 2
            best = lo + int(np.argmin(d2))
            if best < hi or hi == last:
                break
            lo = best
            self.index = best
        self.index = best
        return best


def heading_rate_per_m(
    distance_m: np.ndarray, yaw_rad: np.ndarray, half_window_m: float = 0.5
) -> np.ndarray:
    """Curvature of a path (1/m, + = left) from its vertex distances and yaws.

    At each vertex, the least-squares slope of the unwrapped yaw over the vertices within
    ``half_window_m`` of it (at least its two neighbours), so that the wiggles of a hand-driven
    teach pass are not fed forward as steering. A path of one vertex has zero curvature.
    """
    s = np.asarray(distance_m, dtype=float)
    yaw = np.unwrap(np.asarray(yaw_rad, dtype=float))
    n = s.size
    if n < 2:
        return np.zeros_like(s)
    if np.any(np.diff(s) <= 0):
        raise ValueError("vertex distances must increase strictly")
    idx = np.arange(n)
    lo = np.minimum(np.searchsorted(s, s - half_window_m, side="left"), np.maximum(idx - 1, 0))
    hi = np.maximum(np.searchsorted(s, s + half_window_m, side="right") - 1,
                    np.minimum(idx + 1, n - 1))
    # each window's sums are taken about its own vertex (distances and yaws relative to it):
    # differences of route-long cumulative sums would lose the curvature on long routes. In
    # chunks of rows, so that dense vertices (wide windows) stay bounded in memory.
    width = int(np.max(hi - lo)) + 1
    out = np.empty(n)
    chunk = max(1, 1_000_000 // width)
    for a in range(0, n, chunk):
        b = min(a + chunk, n)
        j = lo[a:b, None] + np.arange(width)[None, :]
        inside = j <= hi[a:b, None]
        j = np.minimum(j, n - 1)
        ds = np.where(inside, s[j] - s[a:b, None], 0.0)
        dy = np.where(inside, yaw[j] - yaw[a:b, None], 0.0)
        count = inside.sum(axis=1)
        cs = np.where(inside, ds - (ds.sum(axis=1) / count)[:, None], 0.0)
        cy = dy - (dy.sum(axis=1) / count)[:, None]
        out[a:b] = (cs * cy).sum(axis=1) / (cs * cs).sum(axis=1)
    return out
