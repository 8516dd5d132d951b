"""Driving the simulated robot: the teach operator, and the closed-loop repeat trial (the robot as
the plant of the one step loop, ``vtr_cli.loop``).

Randomness is drawn from ``numpy.random.default_rng([scenario.seed, trial, stream])`` so that a
trial is reproducible from the scenario file and its number alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from vtr_cli.control.tracker import PathController
from vtr_cli.geometry import (
    NearestVertexTracker,
    compose_planar,
    planar_errors,
    relative_planar,
    wrap_angle,
)
from vtr_cli.loop.core import Step, Truth, completed, drive
from vtr_cli.loop.states import FIX, LOCALIZED, LOST, WAITING, Estimate, Localization
from vtr_cli.loop.steps import SIM_COLUMNS, step_table
from vtr_cli.model.localization import MAX_PRIOR_JUMP_M
from vtr_cli.model.vertices import Vertices
from vtr_cli.params import ControllerParams, IlcParams
from vtr_cli.sim.robot import Robot, RobotState
from vtr_cli.sim.route import Route, build_route
from vtr_cli.sim.scenario import Scenario, Zone
from vtr_cli.sim.terrain import Terrain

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
        dx_end = relative_planar((route.x_m[last], route.y_m[last], route.yaw_rad[last]),
                                 (st.x_m, st.y_m, st.yaw_rad))[0]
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


class _SimPlant:
    """The simulated robot as the loop's plant: its control steps until it passes the last
    vertex, or the time limit; the truth for the row; the operator's interventions; the
    wheel odometry; a robot without a pose stands while it waits for a first fix and is
    stopped when lost (an intervention, the trial unfinished)."""

    def __init__(self, scenario: Scenario, trial: int, robot: Robot, truth: PathController,
                 speed_mps: float, max_steps: int, observer: Observer | None):
        self.scenario, self.robot, self.truth = scenario, robot, truth
        self.speed_mps, self.max_steps, self.observer = speed_mps, max_steps, observer
        self.odometry = WheelOdometry(scenario, trial)
        self.interventions, self.completed, self.lost = 0, False, False
        st = robot.state
        self.odometry.update(0.0, st.x_m, st.y_m, st.yaw_rad)

    def steps(self):
        dt = self.robot.dt_s
        if self.observer:
            self.observer(0.0, self.robot.state, 0.0, 0.0)
        for k in range(self.max_steps):
            st = self.robot.state
            ti, t_lon, t_lat, t_head = self.truth.errors(st.x_m, st.y_m, st.yaw_rad)
            if ti == self.truth.last_vertex and t_lon >= 0.0:
                self.completed = True
                return
            placed = None
            if abs(t_lat) > self.scenario.corridor_m:  # put back at rest on the nearest vertex
                self.interventions += 1
                placed = ti
                self.robot.place(*self.truth.vertex_pose(ti))
                st = self.robot.state
                self.odometry.place(k * dt, st.x_m, st.y_m, st.yaw_rad)
                self.truth.relocate(ti)
                ti, t_lon, t_lat, t_head = self.truth.errors(st.x_m, st.y_m, st.yaw_rad)
            yield Step(k * dt, st, placed=placed, plant={
                "k": k, "truth": (ti, t_lon, t_lat, t_head)})

    def speed(self, step: Step, est: Estimate) -> tuple[float, float]:
        return step.frame.speed_mps, step.frame.speed_mps

    def act(self, step: Step, command, est: Estimate) -> bool:
        if command is None and est.state == LOST:  # stopped: the trial ends unfinished
            self.lost = True
            return False
        v, w = (0.0, 0.0) if command is None else (self.speed_mps, command.omega_cmd_radps)
        st = self.robot.step(v, w)
        t_next = (step.plant["k"] + 1) * self.robot.dt_s
        self.odometry.update(t_next, st.x_m, st.y_m, st.yaw_rad)
        if self.observer:
            self.observer(t_next, st, v, w)
        return True

    def fields(self, step: Step, vertex: int, est: Estimate) -> dict:
        st = step.frame
        ti, _, lat, head = step.plant["truth"]
        posed = est.pose is not None or isinstance(est, Truth)
        if posed and vertex != ti:  # the true errors to the vertex the estimate used (at a
            # turn the heading to the next vertex differs by up to the 3.5 deg vertex rule)
            e_t = planar_errors(st.x_m, st.y_m, st.yaw_rad, *self.truth.vertex_pose(vertex))
            lat, head = e_t.lateral_error_m, e_t.heading_error_rad
        own = {"speed_cmd_mps": self.speed_mps, "true_x_m": st.x_m, "true_y_m": st.y_m,
               "true_yaw_rad": st.yaw_rad, "true_lateral_error_m": lat,
               "true_heading_error_rad": head}
        if step.placed is not None:
            own["status"] = "intervention"
        if not posed:  # no pose: no command
            own |= {"speed_mps": st.speed_mps, "omega_fb_radps": 0.0, "omega_ff_radps": 0.0,
                    "omega_cmd_radps": 0.0}
            if est.state == WAITING:  # it stands still
                own["speed_cmd_mps"] = 0.0
            else:
                own["status"] = "lost"
        return own


class _TruthLocalized:
    """The simulator's truth plus Gaussian noise (scenario ``[localization]``) as the source."""

    def __init__(self, scenario: Scenario, trial: int):
        self.noise = run_rng(scenario, trial, STREAM_LOCALIZATION)
        self.sig_l = scenario.lateral_noise_m
        self.sig_h = math.radians(scenario.heading_noise_deg)

    def observe(self, step: Step) -> Estimate:
        i, lon, lat, head = step.plant["truth"]
        n = self.noise.standard_normal(3)
        return Truth(LOCALIZED, LOCALIZED, FIX, errors=(
            i, lon + self.sig_l * n[0], lat + self.sig_l * n[1],
            wrap_angle(head + self.sig_h * n[2])))


class _Rendered:
    """The pair rendered at the true pose, relocalized by ``localizer``
    (``vtr_cli.sim.vision.VisionLocalizer``), as the source; the motion since a fix is the
    wheel odometry's (the recorded ``/odom``'s model)."""

    def __init__(self, localizer: Callable, localization: Localization,
                 odometry: WheelOdometry):
        self.localizer, self.localization, self.odometry = localizer, localization, odometry
        self.odo_at_fix = odometry.pose

    def observe(self, step: Step) -> Estimate:
        return self.localization.step(step.t_s, step, self)

    def localize(self, step: Step, vertex: int, neighbours: int | None = None,
                 stride: int = 1, prior=None, prior_jump_m: float = MAX_PRIOR_JUMP_M):
        return self.localizer(step.t_s, step.frame, vertex, neighbours=neighbours,
                              stride=stride, prior=prior, prior_jump_m=prior_jump_m)

    def fixed(self, step: Step, fix) -> None:
        self.odo_at_fix = self.odometry.pose

    def motion_since_fix(self, step: Step, stale: bool):
        return relative_planar(self.odo_at_fix, self.odometry.pose), 0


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
    ``ff_speed_mps``, applied at the speed driven through the plant model's ``understeer``):
    the simulated robot as the plant of the one step loop (``vtr_cli.loop.core``).

    Localization is the truth plus Gaussian noise (scenario ``[localization]``), or, with a
    ``localizer`` (``vtr_cli.sim.vision.VisionLocalizer``), vision through the localization
    state machine logs follow too (``vtr_cli.loop.states``): each step relocalizes against
    the keyframes, gated by the prediction; a step that does not is dead-reckoned from the
    last fix with the wheel odometry (``WheelOdometry``, the recorded ``/odom``'s model) for
    at most 1 m and 2 s, after which the robot is lost and stopped (an intervention; the
    trial ends unfinished). A robot put down (at the start, the scenario's random offset from
    vertex 0 unknown to it; after an intervention) waits there for a first fix, standing
    still and claiming no pose (status ``lost``, errors NaN), for at most
    ``MAX_DEAD_RECKON_S``, then it is lost. ``true_vertices`` are then the teach pass's true
    vertex poses, for the true errors. When the true lateral error leaves the corridor
    (``[repeat] corridor_m``) an operator intervenes: the robot is put back at rest on the
    nearest vertex and the run goes on (counted, and marked ``intervention`` in the step
    table). The trial ends when the robot passes the last vertex, or unfinished (lost, or
    after ``TIME_LIMIT_FACTOR`` times its nominal duration).
    """
    route = build_route(scenario.segments)
    terrain = Terrain(route, trial_zones(scenario, trial))
    offset = start_offset(scenario, trial)
    start = true_vertices if true_vertices is not None else vertices
    vx, vy, vyaw = float(start.x_m[0]), float(start.y_m[0]), float(start.yaw_rad[0])
    robot = Robot(scenario.robot, terrain, RobotState(
        *compose_planar((vx, vy, vyaw), (0.0, offset, 0.0))))
    max_yaw = math.radians(scenario.robot.max_yaw_rate_dps)
    ctl = PathController(vertices, controller, ilc, omega_ff_radps, max_yaw, ff_speed_mps,
                         understeer_s2pm2)
    length = float(vertices.distance_m[-1])
    max_steps = int(TIME_LIMIT_FACTOR * length / speed_mps / robot.dt_s) + 300
    # vision: true errors against the true teach poses; the estimate comes from the localizer
    truth = ctl if localizer is None else PathController(
        true_vertices, controller, ilc, omega_ff_radps, max_yaw)
    plant = _SimPlant(scenario, trial, robot, truth, speed_mps, max_steps, observer)
    localization = None
    if localizer is None:
        source = _TruthLocalized(scenario, trial)
    else:  # put down at vertex 0 (where exactly is unknown to it): it waits for a first fix
        localization = Localization(len(vertices), vertices.T_map_vertex,
                                    lambda x, y: ctl.errors(x, y, 0.0)[0], ctl.relocate,
                                    start=WAITING, vertex=0, predict_vertex=False)
        source = _Rendered(localizer, localization, plant.odometry)
    rows = drive(plant, source, ctl, vertices.distance_m, localization)
    table = step_table(rows, SIM_COLUMNS)
    return RepeatRun(table, plant.interventions + int(plant.lost),
                     completed(table["status"], table["distance_m"], vertices.distance_m,
                               plant_end=plant.completed and not plant.lost), offset)
