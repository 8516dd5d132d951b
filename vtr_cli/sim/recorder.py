"""A simulated pass written as the log a real stereo robot records: the sensors' topics at their
rates (images through the pass's camera, CameraInfo, wheel odometry, /cmd_vel, the ground truth),
and the ``vtr_sim`` metadata that says what made the log."""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict

from vtr_cli.geometry import quat_from_matrix, quat_from_yaw
from vtr_cli.logs.writer import LogWriter
from vtr_cli.sim.camera import camera_info_pair
from vtr_cli.sim.drive import WheelOdometry
from vtr_cli.sim.passcam import PassCamera
from vtr_cli.sim.robot import STAMP_ORIGIN_NS, RobotState
from vtr_cli.sim.scenario import Scenario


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
