"""``vtr export trial`` / ``vtr export map``: a trial (or the map alone) as a ROS 2 MCAP log that
Foxglove opens as it is, and ``ros2 bag play`` replays to rviz2.

Every message is a standard ROS 2 type (definitions as rosbag2 records them). Frames: ``map``
(the map's frame; in the simulator also its world frame, the teach pass starting at its origin),
``base_link`` (the estimated robot), ``base_link_true`` (the simulator's truth) and the camera
frame below ``base_link``. Topics (the Foxglove panels: docs/foxglove-layout.json):

- ``/vtr/map/path`` (nav_msgs/Path), ``/vtr/map/vertices`` (geometry_msgs/PoseArray) and
  ``/vtr/map/landmarks`` (sensor_msgs/PointCloud2, every keyframe's landmarks in ``map``), once
  at the start; ``/tf_static`` base_link -> the left camera;
- per step of the trial: ``/vtr/pose/estimated`` and ``/vtr/pose/true``
  (geometry_msgs/PoseStamped) with the same poses on ``/tf``; ``/vtr/pose/vertex`` (the vertex
  the errors are measured from); ``/vtr/localization/status`` (std_msgs/String);
  ``/vtr/step/<column>`` (std_msgs/Float64) for every numeric column of the step table (errors,
  speeds, feedback, feedforward and command yaw rates, inliers, ...; NaN where not measured);
- ``/vtr/keyframe/landmarks`` (PointCloud2 in ``map``) each time the robot reaches another
  vertex: the landmarks relocalization matched against;
- the stereo images of the trial's log (``--record`` of a simulated trial, the LOG of a log
  repeat) on their own topics, when that log is still there.

Log times: a log repeat's frame stamps; a simulated trial's steps from the fixed epoch of
``vtr sim record`` (so that a trial's --record images fall on their steps).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vtr_cli.errors import LogError, OutputExistsError
from vtr_cli.geometry import T_planar, compose_planar, quat_from_matrix
from vtr_cli.logs import messages as m
from vtr_cli.logs.identity import trial_log
from vtr_cli.logs.writer import LogWriter
from vtr_cli.sim.robot import STAMP_ORIGIN_NS
from vtr_cli.store.mapstore import VtrMap, load_map
from vtr_cli.store.trials import read_steps, read_summary, require_trial

PATH = "nav_msgs/msg/Path"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
FLOAT64 = "std_msgs/msg/Float64"
STRING = "std_msgs/msg/String"
EXPORT_MSGDEFS: dict[str, str] = m.msgdefs(PATH, POSE_ARRAY, POINT_CLOUD2, FLOAT64, STRING)

EXPORT_FORMAT, EXPORT_VERSION = "vtr-export-mcap", 1  # the MCAP metadata record "vtr_export"
MAX_MAP_POINTS = 2_000_000  # the map's landmark cloud is thinned (evenly) beyond this many
# step-table columns shown as poses, or that only count or time the rows
_NOT_PLOTTED = ("step", "time_s", "stamp_ns", "true_x_m", "true_y_m", "true_yaw_rad")


@dataclass(frozen=True)
class ExportMcapConfig:
    map_dir: Path
    out: Path
    trial: int | None = None  # None: the map alone
    images: bool = True  # the trial's stereo images, when its log is there
    force: bool = False
    strict: bool = False  # stop at the first corrupt image message instead of leaving it out


@dataclass(frozen=True)
class ExportMcapResult:
    out: str
    trial: int | None
    steps: int
    messages: int
    images: int
    landmarks: int
    images_from: str | None
    skipped_messages: int = 0  # corrupt image messages of the trial's log, left out

    @property
    def degraded(self) -> bool:
        """Images were left out (exit 3)."""
        return self.skipped_messages > 0

    @property
    def degraded_causes(self) -> list[str]:
        return [f"{self.skipped_messages} corrupt messages skipped"] if self.degraded else []

    def to_dict(self) -> dict:
        return asdict(self)


def _pose(T: np.ndarray) -> dict:
    x, y, z = (float(v) for v in T[:3, 3])
    qx, qy, qz, qw = (float(v) for v in quat_from_matrix(T[:3, :3]))
    return {"position": {"x": x, "y": y, "z": z},
            "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def _transform(stamp: int, parent: str, child: str, T: np.ndarray) -> dict:
    p = _pose(T)
    return {"header": m.header(stamp, parent), "child_frame_id": child,
            "transform": {"translation": p["position"], "rotation": p["orientation"]}}


def _cloud(stamp: int, frame: str, xyz: np.ndarray) -> dict:
    xyz = np.ascontiguousarray(xyz, dtype="<f4").reshape(-1, 3)
    return {"header": m.header(stamp, frame), "height": 1, "width": int(xyz.shape[0]),
            "fields": [{"name": n, "offset": 4 * i, "datatype": 7, "count": 1}
                       for i, n in enumerate("xyz")],
            "is_bigendian": False, "point_step": 12, "row_step": 12 * int(xyz.shape[0]),
            "data": xyz.tobytes(), "is_dense": True}


def _in_map(vmap: VtrMap, vertex: int, xyz: np.ndarray) -> np.ndarray:
    T = vmap.vertices.T_map_vertex(vertex)
    return xyz @ T[:3, :3].T + T[:3, 3]


class _Export:
    """Writes the map's and a trial's messages to one log."""

    def __init__(self, out: LogWriter, vmap: VtrMap):
        self.out, self.vmap = out, vmap
        self.counts: Counter[str] = Counter()

    def write(self, topic: str, type_name: str, stamp: int, fields: dict) -> None:
        self.out.write(topic, type_name, stamp, fields)
        self.counts[topic] += 1

    def map_messages(self, stamp: int) -> int:
        """The taught path, its vertices, the landmarks and the camera extrinsic; returns the
        number of landmark points written."""
        v = self.vmap.vertices
        poses = [_pose(v.T_map_vertex(i)) for i in range(len(v))]
        self.write("/vtr/map/path", PATH, stamp, {"header": m.header(stamp, "map"), "poses": [
            {"header": m.header(int(s), "map"), "pose": p}
            for s, p in zip(v.stamp_ns, poses, strict=True)]})
        self.write("/vtr/map/vertices", POSE_ARRAY, stamp,
                   {"header": m.header(stamp, "map"), "poses": poses})
        cam = self.vmap.info.camera
        if cam:
            T_bc = np.asarray(cam["T_base_camera"], dtype=float).reshape(4, 4)
            self.write("/tf_static", m.TF_MESSAGE, stamp, {"transforms": [
                _transform(stamp, "base_link", "camera", T_bc)]})
        kfs = self.vmap.keyframes
        if kfs is None:
            return 0
        clouds = [_in_map(self.vmap, i, kfs[i].xyz) for i in range(len(v))]
        xyz = np.concatenate(clouds) if clouds else np.zeros((0, 3))
        if len(xyz) > MAX_MAP_POINTS:
            xyz = xyz[np.linspace(0, len(xyz) - 1, MAX_MAP_POINTS).astype(np.int64)]
        self.write("/vtr/map/landmarks", POINT_CLOUD2, stamp, _cloud(stamp, "map", xyz))
        return len(xyz)

    def step_messages(self, steps: pd.DataFrame, stamps: np.ndarray) -> None:
        """Poses, transforms, status, every numeric column and the current keyframe, per step."""
        v = self.vmap.vertices
        numeric = [c for c in steps.columns if c not in _NOT_PLOTTED
                   and pd.api.types.is_numeric_dtype(steps[c])]
        values = {c: steps[c].to_numpy(dtype=float) for c in numeric}
        truth = all(c in steps.columns for c in ("true_x_m", "true_y_m", "true_yaw_rad"))
        kfs = self.vmap.keyframes
        yaw_v = v.yaw_rad
        last_vertex = -1
        for k, stamp in enumerate(int(s) for s in stamps):
            row = steps.iloc[k]
            vertex = int(row["vertex"])
            self.write("/vtr/localization/status", STRING, stamp, {"data": str(row["status"])})
            for c in numeric:
                self.write(f"/vtr/step/{c}", FLOAT64, stamp, {"data": float(values[c][k])})
            T_v = v.T_map_vertex(vertex)
            self.write("/vtr/pose/vertex", m.POSE_STAMPED, stamp,
                       {"header": m.header(stamp, "map"), "pose": _pose(T_v)})
            tf = []
            errors = [float(row[c]) for c in ("longitudinal_error_m", "lateral_error_m",
                                               "heading_error_rad")]
            if all(math.isfinite(e) for e in errors):
                # the errors are the planar pose relative to the vertex's x, y and yaw, as the
                # controller measures them (vtr_cli.geometry.planar_errors), inverted
                T_est = T_planar(compose_planar(
                    (float(v.x_m[vertex]), float(v.y_m[vertex]), float(yaw_v[vertex])),
                    tuple(errors)), z_m=float(v.z_m[vertex]))
                self.write("/vtr/pose/estimated", m.POSE_STAMPED, stamp,
                           {"header": m.header(stamp, "map"), "pose": _pose(T_est)})
                tf.append(_transform(stamp, "map", "base_link", T_est))
            if truth and math.isfinite(float(row["true_x_m"])):
                T_true = T_planar((float(row["true_x_m"]), float(row["true_y_m"]),
                                   float(row["true_yaw_rad"])))
                self.write("/vtr/pose/true", m.POSE_STAMPED, stamp,
                           {"header": m.header(stamp, "map"), "pose": _pose(T_true)})
                tf.append(_transform(stamp, "map", "base_link_true", T_true))
            if tf:
                self.write("/tf", m.TF_MESSAGE, stamp, {"transforms": tf})
            if kfs is not None and vertex != last_vertex:
                self.write("/vtr/keyframe/landmarks", POINT_CLOUD2, stamp,
                           _cloud(stamp, "map", _in_map(self.vmap, vertex, kfs[vertex].xyz)))
                last_vertex = vertex

    def images(self, log_path: Path, strict: bool = False) -> tuple[int, int]:
        """Copy the stereo images of a trial's log, as they were recorded; returns how many,
        and how many corrupt ones were left out (``strict``: a LogError at the first)."""
        from vtr_cli.logs.reader import open_log
        from vtr_cli.logs.stereo import detect_stereo

        log = open_log(log_path, strict)
        topics = detect_stereo(log)
        n = 0
        for msg in log.messages([topics.left, topics.right]):
            h = msg.msg.header
            fields = {"header": {"stamp": {"sec": int(h.stamp.sec),
                                           "nanosec": int(h.stamp.nanosec)},
                                 "frame_id": str(h.frame_id)}}
            if msg.type == m.COMPRESSED_IMAGE:
                fields.update(format=str(msg.msg.format), data=bytes(msg.msg.data))
            else:
                fields.update(height=int(msg.msg.height), width=int(msg.msg.width),
                              encoding=str(msg.msg.encoding),
                              is_bigendian=int(msg.msg.is_bigendian), step=int(msg.msg.step),
                              data=bytes(msg.msg.data))
            self.write(msg.topic, msg.type, msg.log_time_ns, fields)
            n += 1
        return n, log.skipped


def step_stamps_ns(steps: pd.DataFrame) -> np.ndarray:
    """Each step's time: a log repeat's frame stamp, else the simulator's epoch + time_s."""
    if "stamp_ns" in steps.columns:
        return steps["stamp_ns"].to_numpy(dtype=np.int64)
    return STAMP_ORIGIN_NS + np.round(steps["time_s"].to_numpy(dtype=float) * 1e9).astype(
        np.int64)


def _overlap(a: Path, b: Path) -> bool:
    """The same path (links resolved), or one inside the other."""
    a, b = a.resolve(), b.resolve()
    return a.is_relative_to(b) or b.is_relative_to(a)


def export_mcap(cfg: ExportMcapConfig) -> ExportMcapResult:
    """Write the map (and trial ``cfg.trial``) to ``cfg.out``; everything is checked first."""
    vmap = load_map(cfg.map_dir)
    steps = summary = None
    images_from = None
    if cfg.trial is not None:
        require_trial(vmap, cfg.trial)
        summary = read_summary(vmap, cfg.trial)
        steps = read_steps(vmap, cfg.trial)
        own = summary.get("record") or summary.get("log")  # never written over, images or not
        if own and _overlap(Path(cfg.out), Path(own)):
            raise OutputExistsError(f"{cfg.out}: is the log of trial {cfg.trial} (its "
                                    "images); give another --out")
        if cfg.images:
            images_from = trial_log(summary, cfg.trial)
    stamps = step_stamps_ns(steps) if steps is not None else None
    v0 = int(vmap.vertices.stamp_ns[0])
    t0 = int(stamps[0]) if stamps is not None and len(stamps) else (v0 or STAMP_ORIGIN_NS)
    n_images = skipped = 0
    with LogWriter(cfg.out, force=cfg.force) as out:
        out.register(EXPORT_MSGDEFS)
        out.metadata("vtr_export", {"format": EXPORT_FORMAT, "version": EXPORT_VERSION,
                                    "map_id": vmap.info.map_id,
                                    "trial": "" if cfg.trial is None else cfg.trial})
        ex = _Export(out, vmap)
        points = ex.map_messages(t0)
        if steps is not None:
            ex.step_messages(steps, stamps)
        if images_from is not None:
            try:
                n_images, skipped = ex.images(images_from, cfg.strict)
            except LogError as exc:
                raise LogError(f"trial {cfg.trial}'s images: {exc}; pass --no-images to "
                               "export without them") from None
        path = out.close()
    return ExportMcapResult(str(path), cfg.trial, 0 if steps is None else len(steps),
                            sum(ex.counts.values()), n_images, points,
                            None if images_from is None else str(images_from), skipped)
