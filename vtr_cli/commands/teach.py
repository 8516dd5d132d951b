"""``vtr teach``: build a map from a teach pass, from a recorded stereo log or in the simulator.

From a log (paper section III): stereo visual odometry (or the poses of ``--odometry TOPIC``)
gives the route; a path vertex is cut every ``vertex_spacing_m`` of travel or
``vertex_rotation_deg`` of rotation, each with a keyframe of the frame's ORB features,
descriptors and 3D landmarks in the vertex frame. The VO tracks against the last vertex's
keyframe. Frames VO cannot track take its motion prior and are counted; a vertex is marked
``tracked = 0`` in the map when any frame since the vertex before it failed (a gap).
The map frame is base_link at the first frame, turned so that z is up when the log has an IMU
at rest there (``map.json`` ``source.gravity`` says whether it is).
"""

from __future__ import annotations

import logging
import math
import os
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from vtr_cli.errors import LogError, VtrError
from vtr_cli.geometry import T_from, invert, pose_from, rotation_angle, rotation_from_rotvec
from vtr_cli.logs.poses import checked_pose, read_poses
from vtr_cli.logs.stereo import StereoOptions
from vtr_cli.logtruth import log_identity
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.model.vertices import MAX_FRAME_TRAVEL_M, Vertices
from vtr_cli.params import TeachParams
from vtr_cli.store.keyframes import KEYFRAMES_DIR, KeyframeWriter
from vtr_cli.store.mapstore import (
    RECORDED_BY_FIELDS,
    finish_map,
    new_map_info,
    staged_map,
    write_map,
)
from vtr_cli.validation import check_document

_log = logging.getLogger(__name__)
Progress = Callable[[int, int], None]  # (frames done, frames in all or 0 when unknown)

# default extrinsic when the log has no /tf_static and --extrinsic is not given: the left
# camera's optical centre at base_link, looking along base_link x (REP 103 axes)
DEFAULT_T_BASE_CAMERA = np.array([[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0],
                                  [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class TeachConfig:
    """What to teach from (a log, or a scenario) and where the map goes."""

    map_dir: Path
    scenario_path: Path | None = None
    log: Path | None = None
    stereo: StereoOptions = field(default_factory=StereoOptions)
    odometry_topic: str | None = None
    extrinsic: tuple[float, ...] | None = None  # x y z qx qy qz qw of the left camera
    teach: TeachParams = field(default_factory=TeachParams)
    force: bool = False
    progress: Progress | None = None


@dataclass(frozen=True)
class TeachResult:
    """The map that was written."""

    map_dir: str
    map_id: str
    vertices: int
    distance_m: float
    duration_s: float
    wall_time_s: float
    frames: int = 0
    vo_failures: int = 0
    unpaired_frames: int = 0
    frames_per_s: float = math.nan  # teach from a log: stereo pairs per second of the loop
    skipped_messages: int = 0  # corrupt messages and image pairs left out (not --strict)
    # teach from a log: the VO's estimate of the offset its stereo disparities were read with
    # (px; true = measured + offset: the rectification's error, see StereoVO)
    disparity_offset_px: float = math.nan

    def to_dict(self) -> dict:
        return asdict(self)


def _write(cfg: TeachConfig, vertices: Vertices, source: dict, spacing: float, rotation: float):
    info = new_map_info(source, vertices, spacing, rotation)
    # write_map holds the map's lock from its check to the swap (a repeat using it: refused)
    return write_map(cfg.map_dir, info, vertices, force=cfg.force)


def teach(cfg: TeachConfig) -> TeachResult:
    """Teach a route from ``cfg.log`` (a stereo log) or ``cfg.scenario_path`` (the simulator)."""
    if cfg.log is not None:
        return _teach_log(cfg)
    if cfg.scenario_path is None:
        raise VtrError("teach needs a LOG or --sim SCENARIO")
    return _teach_sim(cfg)


def _teach_sim(cfg: TeachConfig) -> TeachResult:
    from vtr_cli.sim.drive import drive_teach
    from vtr_cli.sim.scenario import load_scenario

    t0 = time.perf_counter()
    scenario = load_scenario(cfg.scenario_path)
    taught = drive_teach(scenario)
    source = {
        "kind": "sim",
        "scenario": scenario.name,
        "scenario_file": os.path.abspath(cfg.scenario_path),
        "scenario_sha256": scenario.sha256,
        "teach_speed_mps": scenario.teach_speed_mps,
    }
    info = _write(cfg, taught.vertices, source, scenario.teach.vertex_spacing_m,
                  scenario.teach.vertex_rotation_deg)
    return TeachResult(str(cfg.map_dir), info.map_id, len(taught.vertices), info.length_m,
                       taught.duration_s, time.perf_counter() - t0)


def _tf_parents(log) -> dict[str, tuple[str, tuple, tuple, str]]:
    """/tf_static as child frame -> (parent frame, translation, rotation xyzw, where said);
    checked only where :func:`_in_base` walks (a bad transform of a frame not used, which
    ``--extrinsic`` could not mend, stops nothing)."""
    parent: dict[str, tuple[str, tuple, tuple, str]] = {}
    if not any(t.name == "/tf_static" for t in log.topics()):
        return parent
    for m in log.messages(["/tf_static"]):
        for tr in m.msg.transforms:
            p, o = tr.transform.translation, tr.transform.rotation
            where = (f"{log.path}: /tf_static {tr.header.frame_id} -> {tr.child_frame_id} "
                     f"at log time {m.log_time_ns} ns")
            parent[tr.child_frame_id] = (tr.header.frame_id, (p.x, p.y, p.z),
                                         (o.x, o.y, o.z, o.w), where)
    return parent


def _in_base(parent: dict[str, tuple[str, tuple, tuple, str]], frame: str,
             fix: str) -> np.ndarray | None:
    """T_base_frame by walking /tf_static up to base_link, or None when it does not get there;
    a transform on the way that is not a pose is a LogError saying ``fix``."""
    T = np.eye(4)
    for _ in range(len(parent) + 1):  # a cycle in a crafted tree ends here
        if frame == "base_link":
            return T
        if frame not in parent:
            return None
        up, xyz, q, where = parent[frame]
        T, frame = checked_pose(xyz, q, where, fix) @ T, up
    return None


def camera_extrinsic(log, frame_id: str, given: tuple[float, ...] | None) -> tuple[np.ndarray,
                                                                                  str]:
    """T_base_camera of the left camera: ``--extrinsic``, else /tf_static (walking the chain
    from the image's frame up to base_link), else the documented default."""
    if given is not None:
        if len(given) != 7:
            raise VtrError("--extrinsic: give x y z qx qy qz qw (m, unit quaternion)")
        return pose_from(given[:3], given[3:]), "--extrinsic"
    T = _in_base(_tf_parents(log), frame_id, "fix the transform's publisher, or give --extrinsic")
    if T is not None:
        return T, "/tf_static"
    return DEFAULT_T_BASE_CAMERA.copy(), "default (camera at base_link, looking forward)"


IMU_TYPE = "sensor_msgs/msg/Imu"
GRAVITY_MPS2 = 9.81
GRAVITY_WINDOW_S = 1.0  # accelerometer readings averaged from the first image on
# at rest (or driving steadily) the specific force is gravity alone: its size within 5 %, and
# readings that scatter less than this (a vehicle pulling away or braking hard is refused)
GRAVITY_TOLERANCE = 0.05
GRAVITY_MAX_STD_MPS2 = 0.5
NOT_ALIGNED = ("repeat takes lateral and heading errors in the x-y plane of base_link where "
               "teach began: right for a robot that started level, tilted by its roll and "
               "pitch otherwise (a 5 deg start shrinks lateral errors by 0.4 %)")


def gravity_alignment(log, first_ns: int) -> tuple[np.ndarray, dict]:
    """R_map_base0 (3x3): the rotation from base_link at the first frame to a map whose z is
    up, from the log's IMU (``sensor_msgs/Imu``, placed by /tf_static): the mean specific
    force over GRAVITY_WINDOW_S from the first image points up. Yaw is kept (the map's x is
    base_link's heading). Identity, with the reason in the record, when the log has no IMU,
    no transform to it, or readings that are not gravity alone."""
    record: dict = {"aligned": False, "imu_topic": None, "samples": 0, "tilt_deg": None}
    imus = sorted(t.name for t in log.topics() if t.type == IMU_TYPE)
    if not imus:
        return np.eye(3), {**record, "note": "no IMU in the log: " + NOT_ALIGNED}
    record["imu_topic"] = imus[0]
    acc, frame = [], None
    for m in log.messages([imus[0]]):
        h = m.msg.header
        t = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
        if t < first_ns:
            continue
        if t > first_ns + GRAVITY_WINDOW_S * 1e9:
            break
        a = m.msg.linear_acceleration
        acc.append((a.x, a.y, a.z))
        frame = h.frame_id
    record["samples"] = len(acc)
    acc = np.asarray(acc, float).reshape(-1, 3)
    acc = acc[np.all(np.isfinite(acc), axis=1)]
    try:
        T_base_imu = (_in_base(_tf_parents(log), frame, "fix the transform's publisher")
                      if frame is not None else None)
    except LogError as exc:  # only the IMU needs it: the map is taught, not turned
        _log.warning("%s", exc)
        return np.eye(3), {**record, "note": f"{exc}: " + NOT_ALIGNED}
    if len(acc) < 2 or T_base_imu is None:
        why = ("no IMU reading in the first second" if len(acc) < 2 else
               f"no /tf_static from {frame!r} to base_link")
        return np.eye(3), {**record, "note": f"{why}: " + NOT_ALIGNED}
    f = T_base_imu[:3, :3] @ acc.mean(axis=0)
    g = float(np.linalg.norm(f))
    if (abs(g / GRAVITY_MPS2 - 1) > GRAVITY_TOLERANCE
            or float(acc.std(axis=0).max()) > GRAVITY_MAX_STD_MPS2):
        return np.eye(3), {**record, "note": f"the IMU's first second is not gravity alone "
                           f"(mean {g:.2f} m/s^2): " + NOT_ALIGNED}
    up = f / g
    axis = np.cross(up, [0.0, 0.0, 1.0])
    tilt = math.atan2(float(np.linalg.norm(axis)), float(up[2]))
    if np.linalg.norm(axis) < 1e-9:  # level, or upside down: any horizontal axis will do
        axis = np.array([1.0, 0.0, 0.0])
    R = rotation_from_rotvec(axis / np.linalg.norm(axis) * tilt)
    return R, {**record, "aligned": True, "tilt_deg": math.degrees(tilt),
               "note": "z is up (gravity from the IMU at the first frame); repeat takes "
                       "lateral and heading errors in the level plane"}


def _teach_log(cfg: TeachConfig) -> TeachResult:
    from vtr_cli.logs.reader import open_log
    from vtr_cli.logs.stereo import StereoStream, check_paired, choose_stereo
    from vtr_cli.vision.features import KEYPOINT_PLACEMENT, points_ahead
    from vtr_cli.vision.vo import StereoVO

    t0 = time.perf_counter()
    log = open_log(cfg.log, strict=cfg.stereo.strict)
    # what made the log goes into map.json (source.recorded_by), whose reader refuses a key or
    # value it does not know: such a record is refused here, before the work, not by every
    # command after it
    if sim := log.metadata().get("vtr_sim"):
        check_document(sim, {}, RECORDED_BY_FIELDS, f"{log.path}: its vtr_sim metadata record",
                       LogError, "map.json could not hold it; teach a copy without the record "
                       "(vtr convert log LOG --out COPY.mcap)", document=False)
    topics, cal = choose_stereo(log, cfg.stereo)
    first = next(iter(log.messages([topics.left])))
    T_base_cam, extrinsic_source = camera_extrinsic(log, first.msg.header.frame_id, cfg.extrinsic)
    if cal.needs_rectification and cal.left is not None:  # the rectified frame is rotated
        T_base_cam = T_base_cam @ T_from(cal.left.R.T)
    odo = read_poses(log, cfg.odometry_topic) if cfg.odometry_topic else None
    total = next((t.count for t in log.topics() if t.name == topics.left), 0)

    R_map_base0, gravity = gravity_alignment(log, first.msg.header.stamp.sec * 1_000_000_000
                                             + first.msg.header.stamp.nanosec)
    T_map_base0 = T_from(R_map_base0)
    # map frame: base_link at the first frame, turned so that z is up when gravity is known
    vo = StereoVO(cal, T_map_base0 @ T_base_cam)
    spacing = cfg.teach.vertex_spacing_m
    rotation = math.radians(cfg.teach.vertex_rotation_deg)
    stamps, dists, poses, tracked_v = [], [], [], []
    T_odo0 = None
    frames = 0
    all_tracked = True  # every frame since the last vertex was tracked
    # one calibration rectifies and triangulates the whole log: a CameraInfo that changes is
    # refused (unless --calib gives the calibration), as repeat refuses it
    stream = StereoStream(log, topics, cal, one_camera_info=not cfg.stereo.calib)
    T_cam_base = invert(T_base_cam)
    map_id = str(uuid.uuid4())
    # the map's folder is staged (and locked) from the start: keyframes go into it as they are
    # cut, a block at a time, so teach's memory does not grow with the route
    with staged_map(cfg.map_dir, cfg.force) as tmp:
        keyframes = KeyframeWriter(tmp / KEYFRAMES_DIR, map_id)
        t_loop = time.perf_counter()
        for frame, points in points_ahead(stream.pairs(), stream.decode, cal):
            r = vo.track(points)
            frames += 1
            all_tracked &= r.tracked
            if odo is not None:
                T_odo = odo.at(frame.stamp_ns)
                T_odo0 = T_odo if T_odo0 is None else T_odo0
                T_map_base = T_map_base0 @ invert(T_odo0) @ T_odo
            else:
                T_map_base = r.T_world_cam @ T_cam_base
            cut, step = not poses, 0.0
            if poses:
                # the distance from the last vertex, not the sum of every frame's step: a
                # parked camera's jitter (mm a frame) must not add up to a vertex spacing
                last = poses[-1]
                step = float(np.linalg.norm(T_map_base[:3, 3] - last[:3, 3]))
                turn = rotation_angle(invert(last)[:3, :3] @ T_map_base[:3, :3])
                cut = step >= spacing or turn >= rotation
                if step > spacing + MAX_FRAME_TRAVEL_M:  # a map load_map would refuse
                    raise LogError(f"{log.path}: the frame at {frame.stamp_ns / 1e9:.3f} s lies "
                                   f"{step:.1f} m from the last vertex's ({stamps[-1] / 1e9:.3f}"
                                   " s): a gap in the images, or a frame rate too low for the "
                                   "speed; a map's vertices lie at most "
                                   f"{spacing + MAX_FRAME_TRAVEL_M:g} m apart: teach from a "
                                   "log without the gap")
            if cut:
                # the raw triangulated depths (offset 0), not the VO's: its running offset
                # estimate changes from frame to frame (0 px at the first); the map reads
                # every keyframe at its one final offset (MapInfo.keyframe_depths)
                xyz_base = (T_base_cam[:3, :3] @ points.xyz.T).T + T_base_cam[:3, 3]
                stamps.append(frame.stamp_ns)
                dists.append(dists[-1] + step if dists else 0.0)
                poses.append(T_map_base)
                tracked_v.append(all_tracked)
                all_tracked = True
                keyframes.append(Keyframe.from_points(points, xyz_base))
                if r.tracked:  # a frame posed only by the prior is no reference
                    vo.set_reference(r.points, r.T_world_cam)
            if cfg.progress:
                cfg.progress(frames, total)
        loop_s = time.perf_counter() - t_loop
        check_paired(log, topics, stream.stats)
        if len(poses) < 2:
            raise LogError(f"{log.path}: the teach pass gave {len(poses)} vertex; the robot "
                           f"must move at least {spacing} m (frames: {frames})")
        # distances must increase strictly: merge the rare zero-length step of a pure rotation
        dists = np.maximum.accumulate(np.asarray(dists) + np.arange(len(dists)) * 1e-9)
        vertices = Vertices.from_poses(stamps, dists, poses, tracked_v)
        camera = {"calibration": cal.to_dict(), "T_base_camera": T_base_cam.ravel().tolist(),
                  "extrinsic_source": extrinsic_source, "left": topics.left,
                  "right": topics.right,
                  # the VO's final estimate: what the keyframes are read at and repeat
                  # corrects live points with
                  "disparity_offset_px": vo.disparity_offset_px}
        source = {"kind": "log", "log": os.path.abspath(log.path),
                  "odometry": cfg.odometry_topic or "stereo-vo", "gravity": gravity,
                  **({"recorded_by": sim} if sim else {}),
                  "log_identity": log_identity(log.path, stamps[0], stamps[-1])}
        info = replace(new_map_info(source, vertices, spacing, cfg.teach.vertex_rotation_deg),
                       map_id=map_id, camera=camera,
                       keyframes={**keyframes.close(),
                                  "keypoint_placement": KEYPOINT_PLACEMENT,
                                  "disparity_offset_px": 0.0})  # raw depths, stored
        finish_map(tmp, info, vertices)
    wall = time.perf_counter() - t0
    duration = (stamps[-1] - stamps[0]) / 1e9
    unpaired = stream.stats.unpaired_left + stream.stats.unpaired_right
    skipped = log.skipped + stream.stats.corrupt
    if skipped:
        _log.warning("%s: skipped %d corrupt messages or image pairs (--strict stops at the "
                     "first)", log.path, skipped)
    return TeachResult(str(cfg.map_dir), info.map_id, len(vertices), float(dists[-1]), duration,
                       wall, frames, vo.failures, unpaired, frames / loop_s if loop_s > 0 else 0.0,
                       skipped, vo.disparity_offset_px)
