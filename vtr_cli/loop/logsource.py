"""A recorded stereo log as the loop's frame source and plant (``vtr repeat LOG --map DIR``):
every frame relocalized against the map, the controller's command computed as if it drove.

Per frame (paper section III) the localization state machine (``vtr_cli.loop.states``) tries
the frame against the vertex nearest the predicted pose, gated by the prediction; a frame that
does not relocalize is dead-reckoned by visual odometry against the last fixed frame, or where
the view has nothing to track by the wheel odometry (``/odom``), by the simulator's rule
(``control.deadreckon``: for at most 1 m and 2 s); beyond that, or when both fail, it is lost
(NaN errors, never learned from) and the search sweeps until a frame relocalizes again. The
log's robot has driven already: its plant measures the speed (wheel odometry, else the
localized poses') and keeps what it was told (``cmd_topic``) beside the computed command.
Nothing here comes from the simulator.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from vtr_cli.budget import budget_problem, run_cost
from vtr_cli.control.feedback import MIN_SPEED_MPS
from vtr_cli.control.tracker import PathController, StepCommand
from vtr_cli.errors import LocalizationError, LogError
from vtr_cli.geometry import invert, planar
from vtr_cli.logs.poses import read_poses
from vtr_cli.logs.reader import Log, open_log
from vtr_cli.logs.stereo import StereoOptions, StereoStream, check_paired, choose_stereo
from vtr_cli.loop.core import Step, drive
from vtr_cli.loop.states import SEARCHING, Estimate, Localization, search_stride
from vtr_cli.loop.steps import LOG_COLUMNS, step_table
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.model.localization import MAX_PRIOR_JUMP_M
from vtr_cli.params import ControllerParams, IlcParams
from vtr_cli.store.experiences import POSE_BYTES
from vtr_cli.store.keyframes import CACHE_BLOCKS
from vtr_cli.store.mapstore import VtrMap
from vtr_cli.vision.features import placement_warning, points_ahead
from vtr_cli.vision.reloc import REPROJECTION_PX, ExperienceCollector, Relocalizer

_log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]
VISION_SPEED_TAU_S = 0.5  # the low-pass of the speed from the localized poses (no odometry)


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
    (depth scales with it: the 1 % drift goal of the VO). The right cx (``cx_right_px``, taken
    off every disparity) as cx; a map without the key was taught as if it were the left cx."""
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


class LogFrames:
    """The log's stereo frames as the loop's source (``Localization`` through the map's
    relocalizer: ``localize``, ``fixed``, ``motion_since_fix``) and plant (``steps``,
    ``speed``, ``act``, ``fields``)."""

    def __init__(self, log: Log, stream: StereoStream, cal, reloc: Relocalizer,
                 T_base_cam: np.ndarray, localization: Localization,
                 odo, odo_poses, cmd, collector: ExperienceCollector | None,
                 progress: Progress | None, total: int):
        self.log, self.stream, self.cal, self.reloc = log, stream, cal, reloc
        self.T_base_cam, self.localization = T_base_cam, localization
        self.odo, self.odo_poses, self.cmd = odo, odo_poses, cmd
        self.collector, self.progress, self.total = collector, progress, total
        self.fix: tuple[int, Keyframe] | None = None  # its stamp, the frame as a keyframe
        self.vision_speed = 0.0
        self.out_of_order = 0  # pairs whose stamp is not after the one before: left out

    # the plant: the log's frames in order, the robot's measured speed and its own commands
    def steps(self) -> Iterator[Step]:
        t_first: int | None = None
        last = None  # the frame before, to tell a frozen camera
        for k, (frame, pts) in enumerate(points_ahead(self.stream.pairs(), self.stream.decode,
                                                      self.cal)):
            stamp = frame.stamp_ns
            if last is not None and stamp <= last.stamp_ns:  # a step cannot go back in time
                self.out_of_order += 1
                _log.warning("%s: the pair at %d ns is not after the one before (%d ns): left "
                             "out", self.log.path, stamp, last.stamp_ns)
                continue
            stale, last = frozen(frame, last), frame
            pts = self.reloc.corrected(pts)  # depths at the map's disparity offset
            t_first = stamp if t_first is None else t_first
            v_log, w_log = _at_or_before(self.cmd, stamp)
            yield Step((stamp - t_first) / 1e9, (stamp, pts), stale, plant={
                "k": k, "stamp_ns": stamp, "logged_speed_cmd_mps": v_log,
                "logged_omega_cmd_radps": w_log})

    def speed(self, step: Step, est: Estimate) -> tuple[float, float]:
        if est.dt_s > 0:  # along the robot's heading, low-passed: the speed without odometry
            vx, vy, _ = est.velocity
            forward = vx * math.cos(est.pose[2]) + vy * math.sin(est.pose[2])
            self.vision_speed += min(1.0, est.dt_s / VISION_SPEED_TAU_S) * (
                forward - self.vision_speed)
        v_odo = _at_or_before(self.odo, step.plant["stamp_ns"])[0]
        speed = v_odo if math.isfinite(v_odo) else self.vision_speed
        return speed, max(speed, MIN_SPEED_MPS)

    def act(self, step: Step, command: StepCommand | None, est: Estimate) -> bool:
        if self.progress:  # the robot drove already: nothing to apply
            self.progress(step.plant["k"] + 1, self.total)
        return True

    def fields(self, step: Step, vertex: int, est: Estimate) -> dict:
        return {k: v for k, v in step.plant.items() if k != "k"}

    # the source: the frame relocalized, and the motion since the fix
    def observe(self, step: Step) -> Estimate:
        return self.localization.step(step.t_s, step.frame, self, step.stale)

    def localize(self, frame, vertex: int, neighbours: int | None = None, stride: int = 1,
                 prior: np.ndarray | None = None, prior_jump_m: float = MAX_PRIOR_JUMP_M):
        return self.reloc.localize(frame[1], vertex, neighbours, stride=stride, prior=prior,
                                   prior_jump_m=prior_jump_m)

    def fixed(self, frame, fix) -> None:
        stamp, pts = frame
        if self.collector is not None:
            self.collector.offer(pts, fix)
        xyz = (self.T_base_cam[:3, :3] @ pts.xyz.T).T + self.T_base_cam[:3, 3]
        self.fix = (stamp, Keyframe(pts.uv, pts.desc, xyz.astype(np.float32)))

    def motion_since_fix(self, frame, stale: bool):
        # VO against the last fixed frame; where the view has nothing to track either (glare,
        # a blank wall, a frozen camera), the wheel odometry since the fix
        stamp, pts = frame
        d = None if stale else self.reloc.against(pts, self.fix[1])
        if d is not None:
            return planar(d.T_vertex_base), d.inliers
        if self.odo_poses is not None:
            return planar(invert(self.odo_poses.at(self.fix[0])) @ self.odo_poses.at(stamp)), 0
        return None, 0


def check_log_budget(vmap: VtrMap, log, frames: int, rate_hz: float | None,
                     cmd_count: int, experiences: int) -> None:
    """Refuse (LogError, one line naming the log, the option or the map) a repeat of
    ``frames`` stereo frames of ``log`` on ``vmap`` whose memory, estimated before any work
    by the estimate simulated passes use (:func:`vtr_cli.budget.run_cost`), is beyond
    vtr's budget for a run's work: a step a frame; the map's vertices and the lifted band
    over them at the robot's rate (``rate_hz`` from --params, else the log's ``cmd_count``
    commands or its frames over its duration) and speed (the route's length over the log's
    duration); the keyframe blocks a repeat keeps (the largest on disk: stored uncompressed)
    and the experiences' small arrays (when ``experiences`` > 0)."""
    duration_s = log.duration_ns() / 1e9
    verts = vmap.vertices
    length_m = float(verts.distance_m[-1]) if len(verts) else 0.0
    speed = length_m / duration_s if duration_s > 0 and length_m > 0 else 1.0
    counted = cmd_count if cmd_count > 1 else frames
    rate = rate_hz or (counted / duration_s if duration_s > 0 else 1.0)
    sizes = sorted((f.stat().st_size for f in vmap.keyframes.folder.glob("block_*.npz")
                    if f.is_file() and not f.is_symlink()), reverse=True) \
        if vmap.keyframes is not None else []
    held = len(vmap.experiences) if experiences > 0 else 0
    cache = sum(sizes[:CACHE_BLOCKS]) + held * (POSE_BYTES + 3 * 8)
    cost = run_cost(length_m, vmap.info.vertex_spacing_m, speed, rate, steps=frames,
                    vertices=len(verts), cache_bytes=cache)
    source = "--params [plant] control_rate_hz" if rate_hz else f"{log.path}: its rate"
    problem = budget_problem(cost, {
        "steps": (f"{log.path}: its {frames} stereo frames", "repeat on a shorter log"),
        "band": (f"{source} of {rate:g} Hz over the map's {len(verts)} vertices "
                 f"(vertex_spacing_m {vmap.info.vertex_spacing_m:g})",
                 "give the robot's control rate with --params ([plant] control_rate_hz), or "
                 "teach the map again with a larger vertex spacing"),
        "cache": (f"{vmap.path}: its keyframe blocks", "teach the map again (a keyframe of "
                  "fewer features)")})
    if problem:
        raise LogError(problem)


def drive_log(
    vmap: VtrMap,
    log_path,
    stereo: StereoOptions,
    omega_ff_radps: np.ndarray,
    controller: ControllerParams,
    ilc: IlcParams,
    *,
    max_yaw_rate_radps: float,
    odometry_topic: str = "/odom",
    cmd_topic: str = "/cmd_vel",
    progress: Progress | None = None,
    ff_speed_mps: np.ndarray | None = None,
    understeer_s2pm2: float = 0.0,
    experiences: int = 0,
    control_rate_hz: float | None = None,
) -> LogRun:
    """Relocalize every stereo frame of a repeat log against ``vmap`` and compute the commands.

    The measured speed for the feedback law is the wheel odometry's (``odometry_topic``) when
    the log has it, else the speed of the localized poses; the feedforward (learned at
    ``ff_speed_mps``) is applied at that speed. The table keeps the log's ``cmd_topic`` (what
    the robot was really told) beside the computed command, saturated at
    ``max_yaw_rate_radps`` (the robot's, from ``--params [plant]`` or the log's scenario).
    With ``experiences`` > 0 the frames are relocalized against the map's experiences too, and
    the run's ``collector`` holds what it saw for new ones. ``control_rate_hz``: the robot's
    (--params), for the memory estimate checked before the first frame
    (:func:`check_log_budget`). Raises LocalizationError (a map without keyframes), LogError
    (the log, its pair or its rectification, or beyond the memory budget).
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
    check_log_budget(vmap, log, total, control_rate_hz,
                     next((t.count for t in log.topics() if t.name == cmd_topic), 0),
                     experiences)
    # where on the route the log starts is unknown: it starts searching
    localization = Localization(len(verts), verts.T_map_vertex,
                                lambda x, y: ctl.errors(x, y, 0.0)[0], ctl.relocate,
                                start=SEARCHING, stride=search_stride(verts.distance_m))
    # rectified with the first CameraInfo throughout: a log that changes it is refused
    stream = StereoStream(log, topics, cal, one_camera_info=not stereo.calib)
    frames = LogFrames(log, stream, cal, reloc, T_base_cam, localization, odo, odo_poses, cmd,
                       collector, progress, total)
    t_loop = time.perf_counter()
    rows = drive(frames, frames, ctl, verts.distance_m, localization)
    loop_s = time.perf_counter() - t_loop
    check_paired(log, topics, stream.stats)
    if not rows:
        raise LogError(f"{log.path}: no stereo pairs on {topics.left} + {topics.right}")
    steps = step_table(rows, LOG_COLUMNS)
    status = steps["status"]
    unpaired = stream.stats.unpaired_left + stream.stats.unpaired_right
    return LogRun(steps, len(rows), int((status == "localized").sum()),
                  int((status == "dead-reckoned").sum()), int((status == "lost").sum()),
                  unpaired, log.skipped + stream.stats.corrupt + frames.out_of_order, loop_s,
                  odometry_topic if odo is not None else "vision",
                  _rate_hz(cmd[0] if cmd is not None and cmd[0].size > 1
                           else steps["stamp_ns"].to_numpy()), collector)
