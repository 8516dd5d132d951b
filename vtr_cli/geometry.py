"""Poses, angles and projection of a robot pose onto a taught path.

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
    dx = x_m - vx_m
    dy = y_m - vy_m
    c = math.cos(vyaw_rad)
    s = math.sin(vyaw_rad)
    return PathErrors(c * dx + s * dy, -s * dx + c * dy, wrap_angle(yaw_rad - vyaw_rad))


def quat_from_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    """Unit quaternion (qx, qy, qz, qw) of a rotation by ``yaw_rad`` about z."""
    return (0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0))


def rotation_from_quat(qx: float, qy: float, qz: float, qw: float) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (normalised here, so slightly off inputs are fine)."""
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
    """Unit quaternion (qx, qy, qz, qw) of a 3x3 rotation matrix (Shepperd's method)."""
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
    n = math.sqrt(sum(c * c for c in q))
    return tuple(float(c / n) for c in q)


def yaw_from_quat(qx, qy, qz, qw):
    """Yaw (rotation about z, radians) of quaternions (floats or arrays), ZYX convention."""
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def project_to_vertex(T_map_vertex: np.ndarray, T_map_robot: np.ndarray) -> PathErrors:
    """Errors of a 3D robot pose relative to a 3D vertex pose (both 4x4 homogeneous).

    The robot pose is expressed in the vertex frame, then projected into the vertex x-y plane:
    its translation gives the longitudinal and lateral errors, and the heading error is the angle
    of the robot's x axis in that plane.
    """
    T_vertex_robot = np.linalg.solve(T_map_vertex, T_map_robot)
    heading = math.atan2(T_vertex_robot[1, 0], T_vertex_robot[0, 0])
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
