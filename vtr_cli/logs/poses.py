"""Poses in logs: 4x4 transforms from ROS messages, pose topics read whole, interpolation."""

from __future__ import annotations

import math

import numpy as np

from vtr_cli.errors import LogError
from vtr_cli.geometry import quat_from_matrix, rotation_from_quat


def pose_from(xyz, q) -> np.ndarray:
    """4x4 pose from a position (x, y, z) and a quaternion (qx, qy, qz, qw)."""
    T = np.eye(4)
    T[:3, :3] = rotation_from_quat(*q)
    T[:3, 3] = xyz
    return T


def checked_pose(xyz, q, where: str, fix: str) -> np.ndarray:
    """4x4 pose from a message's position and quaternion (xyzw), refusing non-finite values and
    a quaternion off unit length by more than 1 % (a zero one has no rotation) with a
    LogError naming ``where`` and saying ``fix``."""
    xyz, q = np.asarray(xyz, float), np.asarray(q, float)
    norm = float(np.linalg.norm(q))
    if not (np.all(np.isfinite(xyz)) and math.isfinite(norm) and abs(norm - 1.0) < 0.01):
        raise LogError(f"{where}: pose not finite or its quaternion not of unit length "
                       f"(norm {norm:g}); {fix}")
    return pose_from(xyz, q / norm)


def read_poses(log, topic: str) -> tuple[np.ndarray, list[np.ndarray]]:
    """(header stamps in ns, 4x4 poses) of an Odometry or PoseStamped topic of ``log``."""
    types = {t.name: t.type for t in log.topics()}
    if topic not in types:
        raise LogError(f"{log.path}: no odometry topic {topic}; topics there: "
                       f"{', '.join(sorted(types))}")
    if types[topic] not in ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped"):
        raise LogError(f"{log.path}: {topic} is {types[topic]}, not Odometry or PoseStamped")
    stamps, poses = [], []
    for m in log.messages([topic]):
        where = f"{log.path}: {topic} message at log time {m.log_time_ns} ns"
        try:
            pose = m.msg.pose.pose if hasattr(m.msg.pose, "pose") else m.msg.pose
            h = m.msg.header.stamp
            stamp = int(h.sec) * 1_000_000_000 + int(h.nanosec)
            p, o = pose.position, pose.orientation
            xyz, q = np.array([p.x, p.y, p.z], float), np.array([o.x, o.y, o.z, o.w], float)
        except (AttributeError, TypeError, ValueError) as exc:
            raise LogError(f"{where}: not a standard {types[topic]} ({exc})") from None
        stamps.append(stamp)
        poses.append(checked_pose(xyz, q, where, "fix the odometry source or teach with VO"))
    if len(stamps) < 2:
        raise LogError(f"{log.path}: {topic} has fewer than two poses")
    return np.array(stamps), poses


def interpolate_pose(stamps: np.ndarray, poses: list[np.ndarray], t: int) -> np.ndarray:
    """The pose at ``t`` (ns): linear in position, along the shorter arc in rotation."""
    i = int(np.clip(np.searchsorted(stamps, t), 1, len(stamps) - 1))
    a, b = poses[i - 1], poses[i]
    w = float(np.clip((t - stamps[i - 1]) / max(stamps[i] - stamps[i - 1], 1), 0.0, 1.0))
    qa, qb = np.array(quat_from_matrix(a[:3, :3])), np.array(quat_from_matrix(b[:3, :3]))
    if qa @ qb < 0:
        qb = -qb
    q = (1 - w) * qa + w * qb
    T = np.eye(4)
    T[:3, :3] = rotation_from_quat(*q)
    T[:3, 3] = (1 - w) * a[:3, 3] + w * b[:3, 3]
    return T
