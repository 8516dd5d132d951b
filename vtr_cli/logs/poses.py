"""Poses in logs: 4x4 transforms from ROS messages checked, pose topics read whole."""

from __future__ import annotations

import math

import numpy as np

from vtr_cli.errors import LogError
from vtr_cli.geometry import PoseSeries, pose_from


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


def read_poses(log, topic: str) -> PoseSeries:
    """The 4x4 poses of an Odometry or PoseStamped topic of ``log`` at their header stamps
    (ns), as a series to interpolate."""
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
    return PoseSeries(np.array(stamps), poses)
