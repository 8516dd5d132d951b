"""Driving the simulated robot: the teach operator and the closed-loop repeat trial.

Randomness is drawn from ``numpy.random.default_rng([scenario.seed, trial, stream])`` so that a
trial is reproducible from the scenario file and its number alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from vtr_cli.control.deadreckon import (
    MAX_DEAD_RECKON_S,
    DeadReckoner,
    PredictionGate,
    relative,
)
from vtr_cli.control.tracker import PathController
from vtr_cli.geometry import NearestVertexTracker, planar_errors, wrap_angle
from vtr_cli.params import ControllerParams, IlcParams
from vtr_cli.sim.robot import Robot, RobotState
from vtr_cli.sim.route import Route, build_route
from vtr_cli.sim.scenario import Scenario, Zone
from vtr_cli.sim.terrain import Terrain
from vtr_cli.steps import SIM_COLUMNS, StepRow, step_table
from vtr_cli.store.mapstore import Vertices

# random streams of a trial: start offset, localization noise, camera exposure and noise, odometry
STREAM_START, STREAM_LOCALIZATION, STREAM_EXPOSURE, STREAM_NOISE, STREAM_ODOM = 1, 2, 3, 4, 5
STREAM_ZONES = 6

# called after every control step with (time_s, true state, speed command, yaw-rate command)
Observer = Callable[[float, RobotState, float, float], None]
OPERATOR_LOOKAHEAD_S = 2.0  # the operator aims at the route point this many seconds ahead
TIME_LIMIT_FACTOR = 3.0  # a trial taking 3x its nominal time (+30 s) is stopped as not finished
# the wheel odometry's errors, drawn per pass: distance scale (tyre radius, slip), yaw-rate
# scale, gyro bias
ODOM_SCALE_ERROR = 0.015
ODOM_YAW_SCALE_ERROR = 0.03
ODOM_GYRO_BIAS_DPS = 0.2


def run_rng(scenario: Scenario, trial: int, stream: int) -> np.random.Generator:
    """The random stream ``stream`` of ``trial`` (0: the teach pass) of a scenario."""
    return np.random.default_rng([scenario.seed, trial, stream])


class WheelOdometry:
    """The simulated robot's wheel odometry over a pass: the true motion of each control step
    with a distance scale error, a yaw-rate scale error and a gyro bias, drawn once per pass
    (stream ``STREAM_ODOM``), integrated at the step's mid heading into ``pose`` (odom frame).
    The recorded ``/odom`` and the simulator's dead reckoning are this same model."""

    def __init__(self, scenario: Scenario, trial: int):
        rng = run_rng(scenario, trial, STREAM_ODOM)
        self.scale = 1.0 + ODOM_SCALE_ERROR * rng.uniform(-1.0, 1.0)
        self.yaw_scale = 1.0 + ODOM_YAW_SCALE_ERROR * rng.uniform(-1.0, 1.0)
        self.bias_radps = math.radians(ODOM_GYRO_BIAS_DPS) * rng.uniform(-1.0, 1.0)
        self.pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._last: tuple[float, float, float, float] | None = None  # t, true x, y, yaw

    def update(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> tuple[float, float]:
        """Take the true pose at ``t_s``; return the measured speed (m/s) and yaw rate (rad/s)
        since the last one (0, 0 at the first)."""
        last, self._last = self._last, (t_s, x_m, y_m, yaw_rad)
        if last is None:
            return 0.0, 0.0
        dt = t_s - last[0]
        ds = math.hypot(x_m - last[1], y_m - last[2]) * self.scale
        dyaw = math.remainder(yaw_rad - last[3], math.tau) * self.yaw_scale + self.bias_radps * dt
        ox, oy, oyaw = self.pose
        mid = oyaw + dyaw / 2.0
        self.pose = (ox + ds * math.cos(mid), oy + ds * math.sin(mid), oyaw + dyaw)
        return (ds / dt, dyaw / dt) if dt > 0 else (0.0, 0.0)

    def place(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> None:
        """The robot was put at this true pose by hand at ``t_s``: its wheels did not turn, so
        the odometry measures from there on and its ``pose`` does not move (the placement's
        jump is no motion; counted, a fix carried over it would be off by the jump)."""
        self._last = (t_s, x_m, y_m, yaw_rad)


@dataclass(frozen=True)
class TeachPass:
    """The taught path as driven, and the true trajectory of the teach pass."""

    vertices: Vertices
    route: Route
    duration_s: float
    steps: int


def drive_teach(scenario: Scenario, observer: Observer | None = None) -> TeachPass:
    """An operator drives the designed route at the teach speed; vertices are cut as in VT&R.

    The operator steers by pure pursuit on the designed route (a point ``OPERATOR_LOOKAHEAD_S``
    ahead, at least 0.6 m) plus the route's curvature, through the same plant and terrain as the
    repeats, so the taught path is what was really driven. A new vertex is made after
    ``vertex_spacing_m`` of travel or ``vertex_rotation_deg`` of rotation since the last one,
    and one more at the end of the pass.
    """
    route = build_route(scenario.segments)
    terrain = Terrain(route, trial_zones(scenario, 0))
    robot = Robot(scenario.robot, terrain)
    v = scenario.teach_speed_mps
    dt = robot.dt_s
    lookahead_m = max(0.6, OPERATOR_LOOKAHEAD_S * v)
    near = NearestVertexTracker(route.x_m, route.y_m, behind=10, ahead=40)
    step_m = float(route.distance_m[1] - route.distance_m[0])
    ahead_n = max(1, round(lookahead_m / step_m))
    spacing = scenario.teach.vertex_spacing_m
    rotation = math.radians(scenario.teach.vertex_rotation_deg)
    last = len(route.x_m) - 1

    st = robot.state
    stamps, dist, xs, ys, yaws = [0], [0.0], [st.x_m], [st.y_m], [st.yaw_rad]
    travelled = 0.0
    max_steps = int(TIME_LIMIT_FACTOR * route.length_m / v / dt) + 300
    k = 0
    if observer:
        observer(0.0, st, 0.0, 0.0)
    for k in range(1, max_steps + 1):
        i = near.update(st.x_m, st.y_m)
        dx_end = (st.x_m - route.x_m[last]) * math.cos(route.yaw_rad[last]) + (
            st.y_m - route.y_m[last]) * math.sin(route.yaw_rad[last])
        if i == last and dx_end >= 0.0:
            break
        j = min(i + ahead_n, last)
        tx, ty = route.x_m[j] - st.x_m, route.y_m[j] - st.y_m
        alpha = wrap_angle(math.atan2(ty, tx) - st.yaw_rad)
        dist_t = max(math.hypot(tx, ty), 1e-3)
        omega = 2.0 * v * math.sin(alpha) / dist_t + route.curvature_per_m[i] * v
        x0, y0 = st.x_m, st.y_m
        st = robot.step(v, omega)
        if observer:
            observer(k * dt, st, v, omega)
        travelled += math.hypot(st.x_m - x0, st.y_m - y0)
        if (travelled - dist[-1] >= spacing
                or abs(wrap_angle(st.yaw_rad - yaws[-1])) >= rotation):
            stamps.append(round(k * dt * 1e9))
            dist.append(travelled)
            xs.append(st.x_m)
            ys.append(st.y_m)
            yaws.append(st.yaw_rad)
    if travelled - dist[-1] > 1e-3:
        stamps.append(round(k * dt * 1e9))
        dist.append(travelled)
        xs.append(st.x_m)
        ys.append(st.y_m)
        yaws.append(st.yaw_rad)
    return TeachPass(Vertices.planar(stamps, dist, xs, ys, yaws), route, k * dt, k)


@dataclass(frozen=True)
class RepeatRun:
    """One simulated closed-loop trial: its step table and what happened."""

    steps: pd.DataFrame
    interventions: int
    completed: bool
    start_lateral_offset_m: float


def trial_zones(scenario: Scenario, trial: int) -> tuple[Zone, ...]:
    """The zones as pass ``trial`` meets them: a ``random`` zone's effect is scaled by a factor
    drawn uniformly in [-1, 1] for that pass (slope and its side; sand's loss of grip by its
    magnitude), a disturbance that does not repeat from trial to trial."""
    rng = run_rng(scenario, trial, STREAM_ZONES)
    out = []
    for z in scenario.zones:
        if z.random:
            u = float(rng.uniform(-1.0, 1.0))
            z = replace(z, slope_deg=z.slope_deg * u,
                        yaw_gain=1.0 + (z.yaw_gain - 1.0) * abs(u),
                        speed_gain=1.0 + (z.speed_gain - 1.0) * abs(u))
        out.append(z)
    return tuple(out)


def start_offset(scenario: Scenario, trial: int) -> float:
    """This trial's start lateral offset (m): random sign, size 50-100 % of the scenario's."""
    rng = run_rng(scenario, trial, STREAM_START)
    return float(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.0) * scenario.start_lateral_offset_m)


def drive_repeat(
    scenario: Scenario,
    vertices: Vertices,
    trial: int,
    speed_mps: float,
    omega_ff_radps: np.ndarray,
    controller: ControllerParams,
    ilc: IlcParams,
    observer: Observer | None = None,
    localizer: Callable | None = None,
    true_vertices: Vertices | None = None,
    ff_speed_mps: np.ndarray | None = None,
    understeer_s2pm2: float = 0.0,
) -> RepeatRun:
    """Run trial ``trial`` closed loop at ``speed_mps`` with the given feedforward (learned at
    ``ff_speed_mps``, applied at the speed driven through the plant model's ``understeer``).

    Localization is the truth plus Gaussian noise (scenario ``[localization]``), or, with a
    ``localizer`` (``vtr_cli.sim.vision.VisionLocalizer``), vision: each step relocalizes
    against the keyframes; a step that does not is dead-reckoned from the last fix with the
    wheel odometry (``WheelOdometry``, the recorded ``/odom``'s model) by the rule logs
    follow too (``control.deadreckon``: the errors to the vertex nearest the carried pose, for
    at most 1 m and 2 s), after which the robot is lost and stopped (an intervention; the
    trial ends unfinished). A robot that has had no fix since it was placed (at the start, the
    scenario's random offset from vertex 0 unknown to it; after an intervention) has no pose
    to carry: it stands still and takes no step as localized (status ``lost``, errors NaN)
    until a frame relocalizes, for at most ``MAX_DEAD_RECKON_S``, then it is lost.
    ``true_vertices`` are then the teach pass's true vertex poses, for the true errors. When
    the true lateral error leaves the corridor (``[repeat] corridor_m``) an operator
    intervenes: the robot is put back at rest on the nearest vertex and the run goes on
    (counted, and marked ``intervention`` in the step table). The trial ends when the robot
    passes the last vertex, or unfinished (lost, or after ``TIME_LIMIT_FACTOR`` times its
    nominal duration). A relocalization is gated by the prediction as a log repeat's is
    (``control.deadreckon.PredictionGate``).
    """
    route = build_route(scenario.segments)
    terrain = Terrain(route, trial_zones(scenario, trial))
    offset = start_offset(scenario, trial)
    start = true_vertices if true_vertices is not None else vertices
    vx, vy, vyaw = float(start.x_m[0]), float(start.y_m[0]), float(start.yaw_rad[0])
    robot = Robot(scenario.robot, terrain, RobotState(
        vx - offset * math.sin(vyaw), vy + offset * math.cos(vyaw), vyaw))
    max_yaw = math.radians(scenario.robot.max_yaw_rate_dps)
    ctl = PathController(vertices, controller, ilc, omega_ff_radps, max_yaw, ff_speed_mps,
                         understeer_s2pm2)
    noise = run_rng(scenario, trial, STREAM_LOCALIZATION)
    sig_l = scenario.lateral_noise_m
    sig_h = math.radians(scenario.heading_noise_deg)
    dt = robot.dt_s
    length = float(vertices.distance_m[-1])
    max_steps = int(TIME_LIMIT_FACTOR * length / speed_mps / dt) + 300
    rows: list[StepRow] = []
    interventions = 0
    completed = False
    st = robot.state
    # vision: true errors against the true teach poses; the estimate comes from the localizer
    truth = ctl if localizer is None else PathController(
        true_vertices, controller, ilc, omega_ff_radps, max_yaw)
    est_vertex = 0
    reckoner = DeadReckoner()  # no fix yet: the start offset is unknown to the robot
    gate = PredictionGate()  # the pose a fix must agree with, from the estimates' motion
    placed_s = 0.0  # when the robot was last put down (the start, an intervention)
    odometry = WheelOdometry(scenario, trial)
    odometry.update(0.0, st.x_m, st.y_m, st.yaw_rad)
    odo_at_fix = odometry.pose
    lost = False
    if observer:
        observer(0.0, st, 0.0, 0.0)
    for k in range(max_steps):
        ti, t_lon, t_lat, t_head = truth.errors(st.x_m, st.y_m, st.yaw_rad)
        if ti == truth.last_vertex and t_lon >= 0.0:
            completed = True
            break
        status, inliers = "localized", 0
        if abs(t_lat) > scenario.corridor_m:
            interventions += 1
            status = "intervention"
            robot.place(*truth.vertex_pose(ti))
            st = robot.state
            odometry.place(k * dt, st.x_m, st.y_m, st.yaw_rad)
            truth.relocate(ti)
            est_vertex = ti
            reckoner.lose()
            gate = PredictionGate()  # put down by hand: no motion to predict from
            placed_s = k * dt
            ti, t_lon, t_lat, t_head = truth.errors(st.x_m, st.y_m, st.yaw_rad)
        if localizer is None:
            i, (lon, lat, head) = ti, (t_lon, t_lat, t_head)
            n = noise.standard_normal(3)
            lon, lat, head = lon + sig_l * n[0], lat + sig_l * n[1], wrap_angle(head + sig_h * n[2])
        else:
            prior, jump_m = gate.prior(k * dt, vertices.T_map_vertex(est_vertex))
            r = localizer(k * dt, st, est_vertex, prior=prior, prior_jump_m=jump_m)
            if r is not None:
                inliers = r.inliers
                # the pose in the map through the keyframe's vertex, then the errors to the
                # nearest vertex (the keyframe that matched best may lie a vertex or two away)
                T = vertices.T_map_vertex(r.vertex) @ r.T_vertex_base
                pose = (T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0]))
                reckoner.fixed(k * dt, pose)
                odo_at_fix = odometry.pose
            elif reckoner.pose is not None:  # the wheel odometry since the fix
                pose = reckoner.carry(k * dt, relative(odo_at_fix, odometry.pose))
                status = "dead-reckoned" if status == "localized" else status
            else:
                pose = None
            if pose is None and reckoner.pose is None and k * dt - placed_s <= MAX_DEAD_RECKON_S:
                # no fix since it was put down: it waits there for one, claiming no pose
                rows.append(StepRow(
                    k, k * dt, est_vertex, float(vertices.distance_m[est_vertex]),
                    "lost" if status == "localized" else status, speed_mps=st.speed_mps,
                    omega_fb_radps=0.0, omega_ff_radps=0.0, omega_cmd_radps=0.0,
                    speed_cmd_mps=0.0, true_x_m=st.x_m, true_y_m=st.y_m, true_yaw_rad=st.yaw_rad,
                    true_lateral_error_m=t_lat, true_heading_error_rad=t_head))
                st = robot.step(0.0, 0.0)
                odometry.update((k + 1) * dt, st.x_m, st.y_m, st.yaw_rad)
                if observer:
                    observer((k + 1) * dt, st, 0.0, 0.0)
                continue
            if pose is None:
                lost = True
                rows.append(StepRow(
                    k, k * dt, est_vertex, float(vertices.distance_m[est_vertex]), "lost",
                    speed_mps=st.speed_mps, omega_fb_radps=0.0, omega_ff_radps=0.0,
                    omega_cmd_radps=0.0, speed_cmd_mps=speed_mps, true_x_m=st.x_m,
                    true_y_m=st.y_m, true_yaw_rad=st.yaw_rad, true_lateral_error_m=t_lat,
                    true_heading_error_rad=t_head))
                break
            gate.update(k * dt, pose, r is not None)
            est_vertex, lon, lat, head = ctl.errors(*pose)
            i = est_vertex
        c = ctl.command(i, lon, lat, head, st.speed_mps)
        # the true errors for the table, to the vertex the estimate used (at a turn the
        # heading to the next vertex differs by up to the 3.5 deg vertex rule)
        lat, head = t_lat, t_head
        if localizer is not None and i != ti:
            e_t = planar_errors(st.x_m, st.y_m, st.yaw_rad, *truth.vertex_pose(i))
            lat, head = e_t.lateral_error_m, e_t.heading_error_rad
        rows.append(StepRow(
            k, k * dt, i, float(vertices.distance_m[i]) + c.longitudinal_error_m, status,
            c.longitudinal_error_m, c.lateral_error_m, c.heading_error_rad, st.speed_mps,
            c.omega_fb_radps, c.omega_ff_radps, c.omega_cmd_radps, c.ilc_lateral_error_m,
            c.ilc_heading_error_rad, inliers, speed_cmd_mps=speed_mps, true_x_m=st.x_m,
            true_y_m=st.y_m, true_yaw_rad=st.yaw_rad, true_lateral_error_m=lat,
            true_heading_error_rad=head))
        st = robot.step(speed_mps, c.omega_cmd_radps)
        odometry.update((k + 1) * dt, st.x_m, st.y_m, st.yaw_rad)
        if observer:
            observer((k + 1) * dt, st, speed_mps, c.omega_cmd_radps)
    return RepeatRun(step_table(rows, SIM_COLUMNS), interventions + int(lost),
                     completed and not lost, offset)
