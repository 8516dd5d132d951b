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

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vtr_cli.logs.writer import LogWriter
from vtr_cli.sim.drive import drive_repeat, drive_teach
from vtr_cli.sim.passcam import PassCamera
from vtr_cli.sim.recorder import Recorder, sim_metadata
from vtr_cli.sim.robot import RobotState
from vtr_cli.sim.scenario import load_scenario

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
