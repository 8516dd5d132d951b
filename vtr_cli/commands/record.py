"""``vtr sim record``: drive a scenario in the simulator and write what the robot's sensors saw.

The log is a ROS 2 bag in MCAP with the topics a real stereo robot records:

- ``/stereo/{left,right}/image_raw`` (sensor_msgs/Image mono8) or ``.../image_raw/compressed``,
- ``/stereo/{left,right}/camera_info`` (rectified; right ``p[3] = -fx * baseline``),
- ``/ground_truth/pose`` (geometry_msgs/PoseStamped, base_link in world), at the control rate,
- ``/odom`` (nav_msgs/Odometry): wheel odometry with a distance scale error, a yaw-rate scale
  error and a gyro bias, so it drifts like a real robot's,
- ``/cmd_vel`` (geometry_msgs/Twist), ``/tf_static`` (base_link to both optical frames).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vtr_cli.geometry import quat_from_matrix, quat_from_yaw
from vtr_cli.logs.writer import LogWriter
from vtr_cli.sim.camera import camera_info_pair
from vtr_cli.sim.drive import WheelOdometry, drive_repeat, drive_teach
from vtr_cli.sim.passcam import PassCamera
from vtr_cli.sim.robot import STAMP_ORIGIN_NS, RobotState
from vtr_cli.sim.scenario import Scenario, load_scenario

_log = logging.getLogger(__name__)



@dataclass(frozen=True)
class RecordConfig:
    scenario_path: Path
    out: Path
    pass_: str = "teach"
    trial: int = 1
    compressed: str | None = None
    force: bool = False
    rate_hz: float | None = None
    jpeg_quality: int = 90
    # (frames written, frames expected: the route's length at the pass's speed)
    progress: Callable[[int, int], None] | None = None
    time_of_day_h: float | None = None  # the pass's solar hour (None: the scenario's [light])


@dataclass(frozen=True)
class RecordResult:
    log: str
    pass_: str
    frames: int
    duration_s: float
    distance_m: float
    wall_time_s: float
    render_ms_per_pair: float

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pass"] = d.pop("pass_")
        return d


class Recorder:
    """The observer of a simulated pass: renders (through the pass's camera) and writes the
    sensor topics at their rates. ``trial`` 0 is the teach pass."""

    def __init__(self, sc: Scenario, out: LogWriter, trial: int, compressed, rate_hz: float,
                 camera: PassCamera | None = None):
        self.sc, self.out, self.compressed = sc, out, compressed
        self.period_s = 1.0 / rate_hz
        cam = sc.camera
        self.camera = camera or PassCamera(sc, trial)
        self.odometry = WheelOdometry(sc, trial)
        self.info_l, self.info_r = camera_info_pair(cam)
        self.next_frame_s = 0.0
        self.frames = 0
        self.render_s = 0.0
        self.last: RobotState | None = None
        self.last_t = 0.0
        self.distance = 0.0
        q = quat_from_matrix(cam.R_optical_base().T)
        self.out.tf_static(STAMP_ORIGIN_NS, [
            ("base_link", f"stereo_{s}_optical", tuple(cam.camera_in_base(s)), q)
            for s in ("left", "right")])

    def __call__(self, t: float, st: RobotState, v_cmd: float, w_cmd: float) -> None:
        stamp = STAMP_ORIGIN_NS + round(t * 1e9)
        out = self.out
        out.pose("/ground_truth/pose", stamp, "world", (st.x_m, st.y_m, 0.0),
                 quat_from_yaw(st.yaw_rad))
        out.twist("/cmd_vel", stamp, (v_cmd, 0.0, 0.0), (0.0, 0.0, w_cmd))
        if self.last is not None:
            self.distance += math.hypot(st.x_m - self.last.x_m, st.y_m - self.last.y_m)
        v, w = self.odometry.update(t, st.x_m, st.y_m, st.yaw_rad)
        ox, oy, oyaw = self.odometry.pose
        out.odometry("/odom", stamp, "odom", "base_link", (ox, oy, 0.0), quat_from_yaw(oyaw),
                     (v, 0.0, 0.0), (0.0, 0.0, w))
        self.last, self.last_t = RobotState(st.x_m, st.y_m, st.yaw_rad), t
        if t + 1e-9 >= self.next_frame_s:
            self.next_frame_s += self.period_s
            t0 = time.perf_counter()
            left, right = self.camera(t, st)
            self.render_s += time.perf_counter() - t0
            for side, img, info in (("left", left, self.info_l), ("right", right, self.info_r)):
                frame = f"stereo_{side}_optical"
                out.camera_info(f"/stereo/{side}/camera_info", stamp, frame, info)
                out.image(f"/stereo/{side}/image_raw", stamp, frame, img, self.compressed)
            self.frames += 1


def sim_metadata(sc: Scenario, pass_: str, trial: int, time_of_day_h: float) -> dict:
    """The ``vtr_sim`` metadata record of a simulated log: what made it (and in what light)."""
    return {"scenario": sc.name, "scenario_sha256": sc.sha256, "pass": pass_, "trial": trial,
            "stamp_origin_ns": STAMP_ORIGIN_NS, "time_of_day_h": time_of_day_h,
            # the plant, so that `vtr repeat LOG` models the robot that drove it
            "robot": json.dumps(asdict(sc.robot))}


def raw_size_note(pairs: int, width: int, height: int) -> str:
    """What a raw recording will write, said before it starts: ``pairs`` stereo pairs of
    ``width`` x ``height`` mono8 images are ``2 * pairs * width * height`` bytes, which at a
    camera's rate is soon gigabytes."""
    size = 2 * pairs * width * height
    amount = f"{size / 1e9:.1f} GB" if size >= 1e9 else f"{size / 1e6:.0f} MB"
    return (f"recording about {pairs} raw stereo pairs of {width}x{height}: about {amount} of "
            "images (--compressed jpeg or png writes far less)")


def record(cfg: RecordConfig) -> RecordResult:
    """Drive the scenario once (teach: the operator; repeat: the repeat controller on the taught
    path, start offset and exposure of ``trial``) and write the log."""
    t0 = time.perf_counter()
    sc = load_scenario(cfg.scenario_path)
    trial = 0 if cfg.pass_ == "teach" else cfg.trial
    camera = PassCamera(sc, trial, cfg.time_of_day_h)  # an hour out of daylight: refused here
    with LogWriter(cfg.out, force=cfg.force, jpeg_quality=cfg.jpeg_quality) as out:
        # what made this log: a repeat in the simulator can find the true teach poses again
        out.metadata("vtr_sim", sim_metadata(sc, cfg.pass_, cfg.trial, camera.time_of_day_h))
        rate = cfg.rate_hz or sc.camera.rate_hz
        rec = Recorder(sc, out, trial, cfg.compressed, rate, camera)
        speed = sc.teach_speed_mps if cfg.pass_ == "teach" else sc.speed_for_trial(cfg.trial)
        expected = max(2, round(sc.length_m / speed * rate))
        if cfg.compressed is None:
            _log.info(raw_size_note(expected, sc.camera.width, sc.camera.height))

        def observe(t: float, st: RobotState, v_cmd: float, w_cmd: float) -> None:
            before = rec.frames
            rec(t, st, v_cmd, w_cmd)
            if cfg.progress and rec.frames > before:
                cfg.progress(min(rec.frames, expected - 1), expected)

        if cfg.pass_ == "teach":
            drive_teach(sc, observe)
        else:
            taught = drive_teach(sc).vertices
            drive_repeat(sc, taught, cfg.trial, sc.speed_for_trial(cfg.trial),
                         np.zeros(len(taught)), sc.controller, sc.ilc, observe)
        path = out.close()
        if cfg.progress:
            cfg.progress(expected, expected)
    return RecordResult(str(path), cfg.pass_, rec.frames, rec.last_t, rec.distance,
                        time.perf_counter() - t0, 1e3 * rec.render_s / max(rec.frames, 1))
