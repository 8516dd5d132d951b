"""Repeat on a recorded stereo log: every frame relocalized against the map, the controller's
command computed as if it drove (``vtr repeat LOG --map DIR --trial N``).

Per frame (paper section III): the nearest vertex is predicted from the last estimate moved on
by its velocity, the frame is relocalized against that vertex's keyframe and its neighbours
(PnP + RANSAC), the pose is put in the map through the matched vertex and the errors are taken
to the nearest vertex, exactly as in the simulator. A frame that does not relocalize is
dead-reckoned by visual odometry against the last localized frame, or where the view has
nothing to track by the wheel odometry (``/odom``), by the simulator's rule
(``control.deadreckon``: the errors to the vertex nearest the carried pose, for at most 1 m and
2 s); beyond that, or when both fail, it is lost (NaN errors, never learned from) and the
search widens until a frame relocalizes again.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from vtr_cli.control.deadreckon import DeadReckoner, PredictionGate, planar
from vtr_cli.control.feedback import MIN_SPEED_MPS
from vtr_cli.control.tracker import PathController
from vtr_cli.errors import LocalizationError, LogError
from vtr_cli.logs.poses import interpolate_pose, read_poses
from vtr_cli.logs.reader import Log, open_log
from vtr_cli.logs.stereo import StereoOptions, StereoStream, check_paired, choose_stereo
from vtr_cli.params import ControllerParams, IlcParams
from vtr_cli.sim.scenario import DEFAULT_PLANT_MAX_YAW_RATE_DPS
from vtr_cli.steps import LOG_COLUMNS, StepRow, step_table
from vtr_cli.store.experiences import NOT_RELOCALIZED
from vtr_cli.store.keyframes import Keyframe
from vtr_cli.store.mapstore import VtrMap
from vtr_cli.vision.features import placement_warning, points_ahead
from vtr_cli.vision.reloc import (
    MAX_OFFSET_M,
    MAX_PRIOR_JUMP_M,
    ExperienceCollector,
    Relocalizer,
)
from vtr_cli.vision.vo import inv_T

_log = logging.getLogger(__name__)

START_SEARCH = 30  # vertices either side searched (search_stride) for a first fix, and when lost


def search_stride(distance_m: np.ndarray) -> int:
    """Every how many vertices the search for a fix tries: 3 (a third of the cost) where three
    of the map's widest vertex gaps are within the relocalization's MAX_OFFSET_M, so that a
    frame anywhere between two tried vertices lies within half that gate of one; fewer on a
    map of sparse vertices (KITTI's at 10 Hz: 1.2 m, taught on every other frame: 2.4 m)."""
    gaps = np.diff(distance_m)
    widest = float(gaps.max()) if gaps.size else 0.0
    return 3 if widest <= 0 else max(1, min(3, int(MAX_OFFSET_M // widest)))

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class LogRun:
    """One repeat over a recorded log: the per-frame table and what was found."""

    steps: pd.DataFrame
    frames: int
    localized: int
    dead_reckoned: int
    lost: int
    unpaired_frames: int
    skipped_messages: int  # corrupt messages, and pairs out of stamp order, left out
    loop_s: float
    speed_source: str
    control_rate_hz: float  # the robot's: its command topic's rate, else the frame rate
    collector: ExperienceCollector | None = None  # what it saw, for the map's experiences


def _twists(log: Log, topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(stamp_ns, linear x m/s, angular z rad/s) of a Twist/TwistStamped/Odometry topic."""
    kind = log.topic_type(topic)
    if kind is None:
        return None
    stamps, v, w = [], [], []
    for m in log.messages([topic]):
        msg = m.msg
        if kind == "nav_msgs/msg/Odometry":
            tw = msg.twist.twist
        elif kind == "geometry_msgs/msg/TwistStamped":
            tw = msg.twist
        elif kind == "geometry_msgs/msg/Twist":
            tw = msg
        else:
            raise LogError(f"{log.path}: {topic} is {kind}, not Twist, TwistStamped or Odometry")
        stamp = m.log_time_ns
        if hasattr(msg, "header"):
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        stamps.append(stamp)
        v.append(float(tw.linear.x))
        w.append(float(tw.angular.z))
    if not stamps:
        return None
    order = np.argsort(stamps, kind="stable")
    return np.asarray(stamps)[order], np.asarray(v)[order], np.asarray(w)[order]


def _at_or_before(series, stamp_ns: int) -> tuple[float, float]:
    """The latest (v, w) of a twist series at or before ``stamp_ns`` (NaN before the first)."""
    if series is None:
        return math.nan, math.nan
    i = int(np.searchsorted(series[0], stamp_ns, side="right")) - 1
    return (float(series[1][i]), float(series[2][i])) if i >= 0 else (math.nan, math.nan)


def check_same_rectification(taught: dict, cal, log_path) -> None:
    """A LogError naming ``log_path`` and what differs when the log's rectified pair (``cal``)
    is not the map's (``taught``, the map's camera calibration): image size exactly; fx, fy,
    cx, cy so that no landmark's projection moves by more than half the relocalization's
    inlier threshold (at the image's edge for the focal lengths); the baseline within 1 %
    (depth scales with it: the issue's 1 % drift goal). The right cx (``cx_right_px``, taken
    off every disparity) as cx; a map without the key was taught as if it were the left cx."""
    from vtr_cli.vision.reloc import REPROJECTION_PX

    taught = {"cx_right_px": taught["cx_px"], **taught}
    px = REPROJECTION_PX / 2
    limits = {"fx_px": px / (taught["width"] / 2) * taught["fx_px"],
              "fy_px": px / (taught["height"] / 2) * taught["fy_px"],
              "cx_px": px, "cy_px": px, "cx_right_px": px,
              "baseline_m": 0.01 * taught["baseline_m"]}
    differs = [f"{k} {taught[k]} vs {getattr(cal, k)}" for k in ("width", "height")
               if taught[k] != getattr(cal, k)]
    differs += [f"{k} {taught[k]:.6g} vs {getattr(cal, k):.6g} (tolerance {tol:.3g})"
                for k, tol in limits.items() if not abs(getattr(cal, k) - taught[k]) <= tol]
    if differs:
        raise LogError(f"{log_path}: its rectified stereo pair is not the map's ("
                       f"map vs log: {'; '.join(differs)}); repeat with the camera and "
                       "calibration the map was taught with, or teach again")


def drive_log(
    vmap: VtrMap,
    log_path,
    stereo: StereoOptions,
    omega_ff_radps: np.ndarray,
    controller: ControllerParams,
    ilc: IlcParams,
    odometry_topic: str = "/odom",
    cmd_topic: str = "/cmd_vel",
    progress: Progress | None = None,
    ff_speed_mps: np.ndarray | None = None,
    understeer_s2pm2: float = 0.0,
    max_yaw_rate_radps: float = math.radians(DEFAULT_PLANT_MAX_YAW_RATE_DPS),
    experiences: int = 0,
) -> LogRun:
    """Relocalize every stereo frame of a repeat log against ``vmap`` and compute the commands.

    The measured speed for the feedback law is the wheel odometry's (``odometry_topic``) when
    the log has it, else the speed of the localized poses; the feedforward (learned at
    ``ff_speed_mps``) is applied at that speed. The table keeps the log's ``cmd_topic`` (what
    the robot was really told) beside the computed command, saturated at
    ``max_yaw_rate_radps`` (the robot's, from ``--params [plant]`` or the log's scenario).
    With ``experiences`` > 0 the frames are relocalized against the map's experiences too, and
    the run's ``collector`` holds what it saw for new ones.
    """
    if vmap.keyframes is None or not vmap.info.camera:
        raise LocalizationError(f"{vmap.path}: the map has no keyframes; teach it from a stereo "
                                "log (vtr teach LOG) to repeat on a log")
    if note := placement_warning(vmap.info.keyframes, vmap.path / "map.json"):
        _log.warning("%s", note)
    log = open_log(log_path, strict=stereo.strict)
    mc = vmap.info.camera["calibration"]
    if stereo.rectified_fov_deg is None and mc.get("rectified_fov_deg"):  # a fisheye map:
        stereo = replace(stereo, rectified_fov_deg=mc["rectified_fov_deg"])  # its rectification
    topics, cal = choose_stereo(log, stereo)
    check_same_rectification(mc, cal, log.path)
    T_base_cam = np.asarray(vmap.info.camera["T_base_camera"], dtype=float).reshape(4, 4)
    reloc = Relocalizer(vmap, cal, T_base_cam,
                        experiences=vmap.experiences if experiences > 0 else None)
    collector = ExperienceCollector(vmap, T_base_cam) if experiences > 0 else None
    verts = vmap.vertices
    ctl = PathController(verts, controller, ilc, omega_ff_radps, max_yaw_rate_radps,
                         ff_speed_mps, understeer_s2pm2)
    odo = _twists(log, odometry_topic) if odometry_topic else None
    odo_poses = (read_poses(log, odometry_topic)
                 if odo is not None and log.topic_type(odometry_topic) == "nav_msgs/msg/Odometry"
                 else None)
    cmd = _twists(log, cmd_topic) if cmd_topic else None
    total = next((t.count for t in log.topics() if t.name == topics.left), 0)

    rows: list[StepRow] = []
    t_first: int | None = None
    gate = PredictionGate()  # the last estimate, its velocity, the pose a fix must agree with
    reckoner = DeadReckoner()  # the last fix
    fix: tuple[int, Keyframe] | None = None  # its stamp, and the frame as a keyframe (for VO)
    vertex, searching, sweep = 0, True, 0
    stride = search_stride(verts.distance_m)
    vision_speed = 0.0
    counts = {"localized": 0, "dead-reckoned": 0, "lost": 0}
    # rectified with the first CameraInfo throughout: a log that changes it is refused
    stream = StereoStream(log, topics, cal, one_camera_info=not stereo.calib)
    last = None  # the frame before, to tell a frozen camera
    out_of_order = 0  # pairs whose stamp is not after the one before: left out
    t_loop = time.perf_counter()
    for k, (frame, pts) in enumerate(points_ahead(stream.pairs(), stream.decode, cal)):
        stamp = frame.stamp_ns
        if last is not None and stamp <= last.stamp_ns:  # a step cannot go back in time
            out_of_order += 1
            _log.warning("%s: the pair at %d ns is not after the one before (%d ns): left out",
                         log.path, stamp, last.stamp_ns)
            continue
        stale, last = frozen(frame, last), frame
        pts = reloc.corrected(pts)  # depths at the map's disparity offset
        t_first = stamp if t_first is None else t_first
        t_s = (stamp - t_first) / 1e9
        predicted = gate.motion.predict(t_s)
        prior, jump_m = None, MAX_PRIOR_JUMP_M
        if predicted is not None and not searching:  # predict the nearest vertex, and the pose
            vertex = ctl.errors(predicted[0], predicted[1], 0.0)[0]
            prior, jump_m = gate.prior(t_s, verts.T_map_vertex(vertex), predicted)
        if stale:  # the view of an earlier time: no fix, and no VO, at this stamp
            r = None
        elif searching:
            # around the last estimate first, then windows further out on alternate sides, one
            # per frame, so that a log starting anywhere on the route is found in the end
            step = (sweep + 1) // 2 * (1 if sweep % 2 else -1) * (2 * START_SEARCH + 1)
            center = (vertex + step) % len(verts)
            r = reloc.localize(pts, center, START_SEARCH, stride=stride)
            sweep = 0 if r is not None else sweep + 1
            if r is not None:  # refine against the found vertex and its neighbours
                r = reloc.localize(pts, r.vertex) or r
        else:  # gated by the prediction: a pose the robot cannot have reached is no fix
            r = reloc.localize(pts, vertex, prior=prior, prior_jump_m=jump_m)
        status, inliers, pose, used = "lost", 0, None, NOT_RELOCALIZED
        if r is not None:
            pose = planar(verts.T_map_vertex(r.vertex) @ r.T_vertex_base)
            status, inliers, used = "localized", r.inliers, r.experience
            if collector is not None:
                collector.offer(pts, r)
            if searching:
                ctl.relocate(r.vertex)
            searching = False
            xyz = (T_base_cam[:3, :3] @ pts.xyz.T).T + T_base_cam[:3, 3]
            reckoner.fixed(t_s, pose)
            fix = (stamp, Keyframe(pts.uv, pts.desc, xyz.astype(np.float32)))
        elif fix is not None and not searching and not reckoner.expired(t_s):
            # VO against the last fixed frame; where the view has nothing to track either
            # (glare, a blank wall), the wheel odometry since the fix; then the rule the
            # simulator follows too (control.deadreckon)
            d = None if stale else reloc.against(pts, fix[1])
            if d is not None:
                since, inliers = planar(d.T_vertex_base), d.inliers
            elif odo_poses is not None:
                since = planar(inv_T(interpolate_pose(*odo_poses, fix[0])) @
                               interpolate_pose(*odo_poses, stamp))
            else:
                since = None
            pose = reckoner.carry(t_s, since)
            if pose is not None:
                status = "dead-reckoned"
        counts[status] += 1
        if pose is None:
            if not stale:  # lost: widen the search around the last estimate, and gate by
                searching = True  # nothing from before the loss; a frozen frame leaves it
                reckoner.lose()  # all as it was: the next frame is predicted and gated from
                gate.lose()  # the last estimate, over the time since it
                fix = None
            v_log, w_log = _at_or_before(cmd, stamp)
            rows.append(StepRow(len(rows), t_s, vertex, float(verts.distance_m[vertex]), "lost",
                                stamp_ns=stamp, logged_speed_cmd_mps=v_log,
                                logged_omega_cmd_radps=w_log))
            if progress:
                progress(k + 1, total)
            continue
        # since the last estimate, over *its* time (frames lost in between: not one dt)
        dt = t_s - gate.motion.t_s if gate.motion.t_s is not None else 0.0
        vx, vy, _ = gate.update(t_s, pose, status == "localized")
        if dt > 0:  # along the robot's heading, low-passed: the speed when there is no odometry
            forward = vx * math.cos(pose[2]) + vy * math.sin(pose[2])
            vision_speed += min(1.0, dt / 0.5) * (forward - vision_speed)
        vertex, lon, lat, head = ctl.errors(*pose)
        v_odo = _at_or_before(odo, stamp)[0]
        speed = v_odo if math.isfinite(v_odo) else vision_speed
        c = ctl.command(vertex, lon, lat, head, max(speed, MIN_SPEED_MPS))
        v_log, w_log = _at_or_before(cmd, stamp)
        rows.append(StepRow(len(rows), t_s, vertex, float(verts.distance_m[vertex]) + lon,
                            status, lon, lat, head, speed, c.omega_fb_radps, c.omega_ff_radps,
                            c.omega_cmd_radps, c.ilc_lateral_error_m, c.ilc_heading_error_rad,
                            inliers, experience_id=used, stamp_ns=stamp,
                            logged_speed_cmd_mps=v_log, logged_omega_cmd_radps=w_log))
        if progress:
            progress(k + 1, total)
    loop_s = time.perf_counter() - t_loop
    check_paired(log, topics, stream.stats)
    if not rows:
        raise LogError(f"{log.path}: no stereo pairs on {topics.left} + {topics.right}")
    steps = step_table(rows, LOG_COLUMNS)
    unpaired = stream.stats.unpaired_left + stream.stats.unpaired_right
    return LogRun(steps, len(rows), counts["localized"], counts["dead-reckoned"], counts["lost"],
                  unpaired, log.skipped + stream.stats.corrupt + out_of_order, loop_s,
                  odometry_topic if odo is not None else "vision",
                  _rate_hz(cmd[0] if cmd is not None and cmd[0].size > 1
                           else steps["stamp_ns"].to_numpy()), collector)


def frozen(frame, last) -> bool:
    """Whether stereo ``frame`` repeats the images of the frame before it (``last``, None at
    the first) pixel for pixel: a frozen camera (a driver sending its last buffer again under a
    new stamp). Two real exposures always differ (sensor noise, even on a parked robot), so
    such a pair is the view of the earlier time, no measurement at its own stamp."""
    return (last is not None and np.array_equal(frame.left, last.left)
            and np.array_equal(frame.right, last.right))


def _rate_hz(stamps_ns: np.ndarray) -> float:
    """Messages per second over a topic's stamps (10 Hz when they do not tell)."""
    span_s = (stamps_ns[-1] - stamps_ns[0]) / 1e9 if stamps_ns.size > 1 else 0.0
    return (stamps_ns.size - 1) / span_s if span_s > 0 else 10.0

