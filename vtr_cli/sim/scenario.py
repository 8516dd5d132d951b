"""Simulator scenario files (TOML): the route, the robot, the terrain and the trial settings.

Reading validates every key and raises :class:`~vtr_cli.errors.ScenarioError` with a message
that names the file, the key and what a valid value looks like. The keys, their units and
defaults: docs/guide/scenarios.md.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from annotated_types import Ge, Gt, Le

from vtr_cli.budget import budget_problem, run_cost
from vtr_cli.control.laws import REGISTRY
from vtr_cli.errors import ScenarioError
from vtr_cli.model.vertices import MAX_FRAME_TRAVEL_M
from vtr_cli.params import (
    PLANT_LIMITS,
    ControllerParams,
    ControlRateHz,
    DelayS,
    IlcParams,
    LagS,
    TeachParams,
    Understeer,
    YawGain,
)
from vtr_cli.sim.budget import ground_grid
from vtr_cli.sim.route import build_route
from vtr_cli.sim.sun import daylight_hours
from vtr_cli.store.table import read_text
from vtr_cli.validation import bounded, bounds_of, flag, nearest, problem

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

ZONE_KINDS = ("side-slope", "sand", "glare")  # glare: the camera is blinded (repeats only)
# the simulator samples the route every 5 cm and steps every trial through it at the control
# rate: 20 km is 400,000 route samples and, at 0.35 m/s and 10 Hz, 570,000 control steps (a
# step-table row each). A longer route is simulated in parts.
MAX_ROUTE_M = 20_000.0
MAX_SEGMENTS = 10_000
MAX_ZONES = 1_000
MAX_TRIAL_SPEEDS = 1_000


@dataclass(frozen=True)
class RobotParams:
    """Plant of the simulated skid-steer robot (see ``vtr_cli.sim.robot`` for the model)."""

    control_rate_hz: ControlRateHz
    lag_s: LagS
    delay_s: DelayS
    yaw_gain: YawGain
    understeer: Understeer
    max_yaw_rate_dps: Annotated[float, Gt(0.0), Le(720.0)]
    accel_mps2: Annotated[float, Gt(0.0), Le(20.0)] = 0.5
    slope_yaw_per_m: Annotated[float, Ge(0.0)] = 0.8
    slope_yaw_speed_s_per_m: Annotated[float, Ge(0.0)] = 1.0
    slope_slip: Annotated[float, Ge(0.0), Le(1.0)] = 0.05


@dataclass(frozen=True)
class Zone:
    """Terrain: a corridor ``width_m`` either side of the route from ``from_m`` to ``to_m``.

    Effects fade in and out linearly over ``ramp_m`` at both ends.
    """

    kind: str
    from_m: float
    to_m: float
    slope_deg: float = 0.0
    yaw_gain: float = 1.0
    speed_gain: float = 1.0
    width_m: float = 3.0
    ramp_m: float = 0.5
    random: bool = False  # a non-repeating disturbance: its size and sign are drawn each pass


# base_link (x forward, y left, z up) -> camera optical (z forward, x right, y down)
R_OPTICAL_BASE = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class CameraParams:
    """``[camera]``: a rectified stereo pair on the robot."""

    width: int = 640
    height: int = 480
    fx_px: float = 400.0
    baseline_m: float = 0.24
    height_m: float = 0.8
    forward_m: float = 0.3
    pitch_deg: float = 12.0
    rate_hz: float = 10.0
    exposure_jitter: float = 0.1
    noise_dn: float = 2.0
    model: str = "pinhole"  # or "equidistant": a fisheye pair (fx_px its focal, r = f theta_d)
    distortion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # fisheye k1..k4

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, (self.width - 1) / 2.0],
                         [0.0, self.fx_px, (self.height - 1) / 2.0], [0.0, 0.0, 1.0]])

    def R_optical_base(self) -> np.ndarray:
        """Rotation base_link -> optical of both cameras (pitched down by ``pitch_deg``)."""
        p = math.radians(self.pitch_deg)
        pitch = np.array([[math.cos(p), 0.0, math.sin(p)], [0.0, 1.0, 0.0],
                          [-math.sin(p), 0.0, math.cos(p)]])  # about base y: + tilts x down
        return R_OPTICAL_BASE @ pitch.T

    def camera_in_base(self, side: str) -> np.ndarray:
        """Position of the left or right camera's optical centre in base_link (m)."""
        y = self.baseline_m / 2.0 if side == "left" else -self.baseline_m / 2.0
        return np.array([self.forward_m, y, self.height_m])


@dataclass(frozen=True)
class WorldParams:
    """``[world]``: the deterministic scenery."""

    seed: int = 7
    texture_contrast: float = 1.0
    rocks_per_100m2: float = 3.0
    rock_band_m: tuple[float, float] = (2.5, 12.0)
    walls: bool = True
    wall_offset_m: float = 9.0
    wall_height_m: float = 3.0
    ground_res_m: float = 0.02
    ground_range_m: float = 18.0


@dataclass(frozen=True)
class LightParams:
    """``[light]``: the sun of the passes (``vtr_cli.sim.sun``), in solar hours.

    The teach pass (trial 0) runs at ``time_of_day_h`` and repeat trial N at
    ``time_of_day_h + N * hours_per_trial``; an hour outside the day's daylight is refused.
    """

    time_of_day_h: Annotated[float, Ge(0.0), Le(24.0)] = 12.0
    hours_per_trial: Annotated[float, Ge(-24.0), Le(24.0)] = 0.0
    latitude_deg: Annotated[float, Ge(-90.0), Le(90.0)] = 50.0
    # midsummer: at 50 N sunrise about 04:00, sunset about 20:00
    day_of_year: Annotated[int, Ge(1), Le(366)] = 172

    def hour_for_trial(self, trial: int, override_h: float | None = None,
                       source: str = "<memory>") -> float:
        """The solar hour of pass ``trial`` (0: teach), or ``override_h`` (``--time-of-day``),
        checked against sunrise and sunset: ScenarioError naming the trial and the hour."""
        hour = override_h if override_h is not None else \
            self.time_of_day_h + trial * self.hours_per_trial
        rise, set_ = daylight_hours(self.latitude_deg, self.day_of_year)
        if not rise < set_ or not rise <= hour <= set_:
            what = "the teach pass" if trial == 0 else f"trial {trial}"
            how = "--time-of-day" if override_h is not None else \
                "[light] time_of_day_h + trial * hours_per_trial"
            when = ("in polar night: the sun does not rise" if rise == set_ else
                    f"{'before sunrise' if hour < rise else 'after sunset'} (daylight "
                    f"{rise:.2f}-{set_:.2f} h)")
            raise ScenarioError(
                f"{source}: {what} would run at {hour:.2f} h solar time ({how}), {when} at "
                f"latitude {self.latitude_deg:g} on day {self.day_of_year}; choose an hour in "
                "daylight")
        return hour


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario file."""

    name: str
    seed: int
    segments: tuple[tuple[float, float], ...]
    teach_speed_mps: float
    robot: RobotParams
    zones: tuple[Zone, ...]
    lateral_noise_m: float
    heading_noise_deg: float
    speeds_mps: tuple[float, ...]
    start_lateral_offset_m: float
    corridor_m: float = 0.5
    controller: ControllerParams = field(default_factory=ControllerParams)
    ilc: IlcParams = field(default_factory=IlcParams)
    teach: TeachParams = field(default_factory=TeachParams)
    camera: CameraParams = field(default_factory=CameraParams)
    world: WorldParams = field(default_factory=WorldParams)
    light: LightParams = field(default_factory=LightParams)
    source: str = "<memory>"
    sha256: str = ""

    @property
    def length_m(self) -> float:
        """Length of the designed route (m)."""
        return sum(length for length, _ in self.segments)

    def speed_for_trial(self, trial: int) -> float:
        """Repeat speed of ``trial`` (1-based): the trial's entry of ``speeds``, or the last one."""
        return self.speeds_mps[min(trial, len(self.speeds_mps)) - 1]


class _Reader:
    """Typed access to one TOML table with messages naming the file and the key."""

    def __init__(self, source: str, table: dict[str, Any], prefix: str):
        self.source = source
        self.table = table
        self.prefix = prefix
        self.known: set[str] = set()  # every key the parser asked for, present or not
        self.children: list[_Reader] = []

    def fail(self, key: str, what: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {self.prefix}{key} {what}")

    def missing(self, key: str, error: ScenarioError) -> ScenarioError:
        """The error of a required ``key`` absent: ``error``, or, where the table holds it
        spelled in other case (``[Robot]``), the unknown key's error naming it."""
        typed = next((k for k in self.table if k != key and k.casefold() == key.casefold()),
                     None)
        if typed is None:
            return error
        what = f"section [{typed}]" if isinstance(self.table[typed], dict) else typed
        return ScenarioError(f"{self.source}: {self.prefix}{what} is not a known key (did you "
                             f"mean {key}?); fix or remove it")

    def has(self, key: str) -> bool:
        self.known.add(key)
        return key in self.table

    def raw(self, key: str, default: Any = None) -> Any:
        """The value as written (the caller validates it)."""
        self.known.add(key)
        return self.table.get(key, default)

    def refuse_unknown(self) -> None:
        """Raise on the first key (or section) no reader asked for, naming the nearest known
        key: a typo (``corridor`` for ``corridor_m``, ``[robot2]``) would otherwise run the
        experiment as if the key were absent."""
        for key in self.table:
            if key not in self.known:
                near = nearest(key, self.known)
                what = f"section [{key}]" if isinstance(self.table[key], dict) else key
                hint = (f"did you mean {near}?" if near else "this table takes no keys")
                raise ScenarioError(f"{self.source}: {self.prefix}{what} is not a known key "
                                    f"({hint}); fix or remove it")
        for child in self.children:
            child.refuse_unknown()

    def number(
        self, key: str, default: float | None = None, *, minimum: float | None = None,
        positive: bool = False, maximum: float | None = None, above: bool = False,
    ) -> float:
        self.known.add(key)
        if key not in self.table:
            if default is None:
                raise self.missing(key, self.fail(key, "is missing: add it (a number)"))
            return default
        value = self.table[key]
        kind = bounded("float", 0.0 if positive else minimum, positive or above, maximum)
        if (wrong := problem(kind, value)) is not None:
            raise self.fail(key, wrong)
        return float(value)

    def integer(self, key: str, default: int | None = None, *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        self.known.add(key)
        if key not in self.table:
            if default is None:
                raise self.missing(key, self.fail(key, "is missing: add it (an integer)"))
            return default
        value = self.table[key]
        if (wrong := problem(bounded("int", minimum, False, maximum), value)) is not None:
            raise self.fail(key, wrong)
        return value

    def string(self, key: str, default: str | None = None) -> str:
        self.known.add(key)
        if key not in self.table:
            if default is None:
                raise self.missing(key, self.fail(key, "is missing: add it (a string)"))
            return default
        value = self.table[key]
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"must be a non-empty string, got {value!r}")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        self.known.add(key)
        value = self.table.get(key, default)
        if (wrong := problem(flag, value)) is not None:
            raise self.fail(key, wrong)
        return value

    def sub(self, key: str, required: bool = True) -> _Reader:
        self.known.add(key)
        if key not in self.table:
            if required:
                raise self.missing(key, ScenarioError(
                    f"{self.source}: table [{key}] is missing: add it"))
            return _Reader(self.source, {}, f"[{key}] ")
        value = self.table[key]
        if not isinstance(value, dict):
            raise ScenarioError(f"{self.source}: {key} must be a table [{key}], got {value!r}")
        child = _Reader(self.source, value, f"[{key}] ")
        self.children.append(child)
        return child


CAMERA_MODELS = ("pinhole", "equidistant")


def _fisheye_distortion(cam: _Reader) -> tuple[float, float, float, float]:
    """``[camera] distortion = [k1, k2, k3, k4]`` of an equidistant (Kannala-Brandt) pair."""
    raw = cam.table.get("distortion", list(CameraParams.distortion))
    if not isinstance(raw, list) or len(raw) != 4:
        raise cam.fail("distortion", f"must be [k1, k2, k3, k4], got {raw!r}")
    return tuple(_Reader(cam.source, {f"distortion[{i}]": v}, cam.prefix).number(
        f"distortion[{i}]", minimum=-1.0, maximum=1.0) for i, v in enumerate(raw))


def _segments(path: _Reader) -> tuple[tuple[float, float], ...]:
    raw = path.raw("segments")
    if raw is None:
        raise path.missing("segments", path.fail(
            "segments", "is missing: add [[length_m, curvature_per_m], ...]"))
    if not isinstance(raw, list) or not raw:
        raise path.fail("segments", "must be a non-empty list of [length_m, curvature_per_m]")
    if len(raw) > MAX_SEGMENTS:
        raise path.fail("segments", f"has {len(raw)} entries, more than {MAX_SEGMENTS}")
    segments = []
    for i, seg in enumerate(raw):
        ok = (
            isinstance(seg, list) and len(seg) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in seg)
        )
        if not ok:
            raise path.fail(f"segments[{i}]", f"must be [length_m, curvature_per_m], got {seg!r}")
        length, curvature = float(seg[0]), float(seg[1])
        if not (math.isfinite(length) and math.isfinite(curvature)):
            raise path.fail(f"segments[{i}]", f"must be finite, got {seg!r}")
        if length <= 0:
            raise path.fail(f"segments[{i}]", f"length must be > 0 m, got {length!r}")
        if abs(curvature) > 5.0:
            raise path.fail(f"segments[{i}]",
                            f"curvature must be within +-5 1/m, got {curvature!r}")
        segments.append((length, curvature))
    total = sum(length for length, _ in segments)
    if total > MAX_ROUTE_M:
        raise path.fail("segments", f"make a route of {total:g} m, longer than the simulator's "
                        f"{MAX_ROUTE_M:g} m (every trial steps through the whole route at the "
                        "control rate); simulate it in parts")
    return tuple(segments)


def _zone(source: str, index: int, raw: Any, length_m: float) -> Zone:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: zones[{index}] must be a table [[zones]], got {raw!r}")
    z = _Reader(source, raw, f"zones[{index}].")
    kind = z.string("kind")
    if kind not in ZONE_KINDS:
        raise z.fail("kind", f"is unknown: {kind!r}; use one of {', '.join(ZONE_KINDS)}")
    from_m = z.number("from_m", minimum=0.0)
    to_m = z.number("to_m", minimum=0.0)
    if to_m <= from_m:
        raise z.fail("to_m", f"must be greater than from_m ({from_m:g}), got {to_m:g}")
    if from_m >= length_m:
        raise z.fail("from_m", f"lies beyond the route's end ({length_m:g} m)")
    common = dict(
        kind=kind, from_m=from_m, to_m=to_m,
        width_m=z.number("width_m", 3.0, positive=True),
        ramp_m=z.number("ramp_m", 0.5, minimum=0.0),
        random=z.boolean("random", False),
    )
    if kind == "side-slope":
        zone = Zone(slope_deg=z.number("slope_deg", minimum=-45.0, maximum=45.0), **common)
    elif kind == "glare":
        zone = Zone(**common)
    else:
        zone = Zone(
            yaw_gain=z.number("yaw_gain", 0.6, positive=True, maximum=2.0),
            speed_gain=z.number("speed_gain", 0.9, positive=True, maximum=2.0),
            **common,
        )
    z.refuse_unknown()  # e.g. a sand zone's slope_deg would be ignored
    return zone


def _tuning(top: _Reader) -> tuple[ControllerParams, IlcParams]:
    """The optional [controller] and [ilc] sections (defaults where absent)."""
    controller = _section(top.sub("controller", required=False), ControllerParams)
    i = top.sub("ilc", required=False)
    ilc = _section(i, IlcParams)
    if ilc.law not in REGISTRY:
        raise i.fail("law", f"is unknown: {ilc.law!r}; use {', '.join(REGISTRY)}")
    if (problem := REGISTRY[ilc.law].check(ilc)) is not None:
        raise i.fail(*problem)
    return controller, ilc


def _section(r: _Reader, cls: type) -> Any:
    """A parameter dataclass (``params.IlcParams``, ``RobotParams``, ...) from its section,
    each field of its type within the dataclass's bounds (``validation.bounds_of``), its
    default where absent (a field without one must be there)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        default = None if f.default is dataclasses.MISSING else f.default
        base = hints[f.name]
        base = typing.get_args(base)[0] if typing.get_origin(base) is Annotated else base
        lo, hi, above = bounds_of(cls, f.name)
        if base is bool:
            values[f.name] = r.boolean(f.name, default)
        elif base is int:
            values[f.name] = r.integer(f.name, default, minimum=lo, maximum=hi)
        elif base is float:
            values[f.name] = r.number(f.name, default, minimum=lo, above=above, maximum=hi)
        else:
            values[f.name] = r.string(f.name, default)
    return cls(**values)


def _plant_number(r: _Reader, key: str, default: float | None = None) -> float:
    """A robot's (plant's) parameter within :data:`vtr_cli.params.PLANT_LIMITS`."""
    lo, hi, above = PLANT_LIMITS[key]
    return r.number(key, default, minimum=None if above else lo, positive=above, maximum=hi)


def _robot(r: _Reader) -> RobotParams:
    """The [robot] section."""
    return _section(r, RobotParams)


def robot_from_table(table: Any, source: str) -> RobotParams:
    """A [robot] table from elsewhere (a log's ``vtr_sim`` record), validated as a scenario's."""
    if not isinstance(table, dict):
        raise ScenarioError(f"{source}: robot must be a table, got {table!r}")
    top = _Reader(source, {"robot": table}, "")
    robot = _robot(top.sub("robot"))
    top.refuse_unknown()
    return robot


DEFAULT_PLANT_MAX_YAW_RATE_DPS = 60.0  # a log's command saturation when [plant] does not say


def load_tuning(path: Path) -> tuple[ControllerParams, IlcParams, dict[str, float]]:
    """[controller], [ilc] and [plant] (``delay_s``, ``lag_s``, ``yaw_gain``, ``understeer``,
    ``control_rate_hz``, ``max_yaw_rate_dps``: the robot as the convergence check, the
    feedforward's speed schedule and the command's saturation model it) of a TOML file. A
    scenario file will do: it is validated whole, and its [robot] is the plant."""
    text = read_text(path, ScenarioError, "no such parameter file; check the path",
                     what="parameter file")
    try:
        doc = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:  # nested past the parser
        raise ScenarioError(f"{path}: not valid TOML ({exc}); fix the syntax") from None
    if "robot" in doc and "plant" not in doc:
        sc = parse_scenario(text, str(path))
        return sc.controller, sc.ilc, plant_of(sc.robot)
    top = _Reader(str(path), doc, "")
    pl = top.sub("plant", required=False)
    plant = {k: _plant_number(pl, k, default) for k, default in
             (("delay_s", 0.0), ("lag_s", 0.0), ("yaw_gain", 1.0), ("understeer", 0.0))}
    plant |= {  # 0: the log's (the rate of its command topic, else of its frames)
             "control_rate_hz": pl.number("control_rate_hz", 0.0, minimum=0.0,
                                          maximum=PLANT_LIMITS["control_rate_hz"][1]),
             "max_yaw_rate_dps": pl.number("max_yaw_rate_dps", DEFAULT_PLANT_MAX_YAW_RATE_DPS,
                                           positive=True, maximum=720.0)}
    controller, ilc = _tuning(top)
    top.refuse_unknown()
    return controller, ilc, plant


def plant_of(robot: RobotParams) -> dict[str, float]:
    """A scenario's robot as ``load_tuning``'s [plant]."""
    return {"delay_s": robot.delay_s, "lag_s": robot.lag_s, "yaw_gain": robot.yaw_gain,
            "understeer": robot.understeer, "control_rate_hz": robot.control_rate_hz,
            "max_yaw_rate_dps": robot.max_yaw_rate_dps}


def validated_ilc(base: IlcParams, settings: dict, source: str) -> IlcParams:
    """``base`` with ``settings`` (e.g. a map's ``tuning.json``) over it, validated as a
    scenario's [ilc] is: ``lookahead = 1`` (which learns nothing) or an unknown law is refused
    here, not applied."""
    if not isinstance(settings, dict):
        raise ScenarioError(f"{source}: ilc must be a table of [ilc] settings, got {settings!r}")
    top = _Reader(source, {"ilc": {**dataclasses.asdict(base), **settings}}, "")
    _, ilc = _tuning(top)
    top.refuse_unknown()
    return ilc


def _light(li: _Reader) -> LightParams:
    """The optional [light] section; the teach pass's hour must lie in daylight."""
    light = _section(li, LightParams)
    light.hour_for_trial(0, source=li.source)
    return light


def parse_scenario(text: str, source: str = "<memory>") -> Scenario:
    """Parse and validate scenario TOML ``text``; ``source`` names the file in messages."""
    try:
        doc = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:  # nested past the parser
        raise ScenarioError(f"{source}: not valid TOML ({exc}); fix the syntax") from None
    top = _Reader(source, doc, "")
    path = top.sub("path")
    segments = _segments(path)
    length_m = sum(s[0] for s in segments)

    robot = _robot(top.sub("robot"))

    raw_zones = top.raw("zones", [])
    if not isinstance(raw_zones, list):
        raise ScenarioError(f"{source}: zones must be an array of tables [[zones]]")
    if len(raw_zones) > MAX_ZONES:
        raise ScenarioError(f"{source}: {len(raw_zones)} zones, more than {MAX_ZONES}")
    zones = tuple(_zone(source, i, z, length_m) for i, z in enumerate(raw_zones))

    loc = top.sub("localization")
    rep = top.sub("repeat")
    if rep.has("speeds"):
        raw = rep.raw("speeds")
        if not isinstance(raw, list) or not raw:
            raise rep.fail("speeds", "must be a non-empty list of speeds in m/s")
        if len(raw) > MAX_TRIAL_SPEEDS:
            raise rep.fail("speeds", f"has {len(raw)} entries, more than {MAX_TRIAL_SPEEDS}")
        speeds = tuple(
            _Reader(source, {"speeds": v}, f"[repeat] speeds[{i}] ").number("speeds", positive=True)
            for i, v in enumerate(raw)
        )
    elif rep.has("speed_mps"):
        speeds = (rep.number("speed_mps", positive=True, maximum=10.0),)
    else:
        raise rep.missing("speed_mps", rep.fail(
            "speed_mps", "is missing: add speed_mps = 0.35 (or speeds = [...])"))
    if max(speeds) > 10.0:
        raise rep.fail("speeds", "must be <= 10 m/s")

    controller, ilc = _tuning(top)
    t = top.sub("teach", required=False)
    teach = TeachParams(
        vertex_spacing_m=t.number("vertex_spacing_m", TeachParams.vertex_spacing_m, positive=True,
                                  maximum=MAX_FRAME_TRAVEL_M),
        vertex_rotation_deg=t.number(
            "vertex_rotation_deg", TeachParams.vertex_rotation_deg, positive=True
        ),
    )
    cam = top.sub("camera", required=False)
    camera = CameraParams(
        width=cam.integer("width", CameraParams.width, minimum=16, maximum=4096),
        height=cam.integer("height", CameraParams.height, minimum=16, maximum=4096),
        fx_px=cam.number("fx_px", CameraParams.fx_px, positive=True),
        baseline_m=cam.number("baseline_m", CameraParams.baseline_m, positive=True, maximum=2.0),
        height_m=cam.number("height_m", CameraParams.height_m, positive=True, maximum=5.0),
        forward_m=cam.number("forward_m", CameraParams.forward_m),
        pitch_deg=cam.number("pitch_deg", CameraParams.pitch_deg, minimum=-30.0, maximum=60.0),
        rate_hz=cam.number("rate_hz", CameraParams.rate_hz, positive=True, maximum=100.0),
        exposure_jitter=cam.number("exposure_jitter", CameraParams.exposure_jitter, minimum=0.0,
                                   maximum=0.5),
        noise_dn=cam.number("noise_dn", CameraParams.noise_dn, minimum=0.0, maximum=50.0),
        model=cam.string("model", CameraParams.model),
        distortion=_fisheye_distortion(cam),
    )
    if camera.model not in CAMERA_MODELS:
        raise cam.fail("model", f"is unknown: {camera.model!r}; use {' or '.join(CAMERA_MODELS)}")
    if cam.has("distortion") and camera.model != "equidistant":
        raise cam.fail("distortion", 'is for model = "equidistant" (k1..k4)')
    wo = top.sub("world", required=False)
    band = (wo.number("rock_min_offset_m", WorldParams.rock_band_m[0], minimum=0.0),
            wo.number("rock_max_offset_m", WorldParams.rock_band_m[1], positive=True))
    if band[1] <= band[0]:
        raise wo.fail("rock_max_offset_m", "must be greater than rock_min_offset_m")
    world = WorldParams(
        seed=wo.integer("seed", WorldParams.seed, minimum=0),
        texture_contrast=wo.number("texture_contrast", WorldParams.texture_contrast,
                                   positive=True, maximum=3.0),
        rocks_per_100m2=wo.number("rocks_per_100m2", WorldParams.rocks_per_100m2, minimum=0.0,
                                  maximum=50.0),
        rock_band_m=band,
        walls=wo.boolean("walls", WorldParams.walls),
        wall_offset_m=wo.number("wall_offset_m", WorldParams.wall_offset_m, positive=True),
        wall_height_m=wo.number("wall_height_m", WorldParams.wall_height_m, positive=True),
        ground_res_m=wo.number("ground_res_m", WorldParams.ground_res_m, minimum=0.005,
                               maximum=0.2),
        ground_range_m=wo.number("ground_range_m", WorldParams.ground_range_m, positive=True),
    )
    light = _light(top.sub("light", required=False))
    scenario = Scenario(
        name=top.string("name"),
        seed=top.integer("seed", minimum=0),
        segments=segments,
        teach_speed_mps=path.number("teach_speed_mps", 0.3, positive=True, maximum=10.0),
        robot=robot,
        zones=zones,
        lateral_noise_m=loc.number("lateral_noise_m", minimum=0.0, maximum=1.0),
        heading_noise_deg=loc.number("heading_noise_deg", minimum=0.0, maximum=45.0),
        speeds_mps=speeds,
        start_lateral_offset_m=rep.number("start_lateral_offset_m", minimum=0.0, maximum=5.0),
        corridor_m=rep.number("corridor_m", 0.5, positive=True, maximum=5.0),
        controller=controller,
        ilc=ilc,
        teach=teach,
        camera=camera,
        world=world,
        light=light,
        source=source,
        sha256=hashlib.sha256(text.encode()).hexdigest(),
    )
    top.refuse_unknown()
    _check_budget(scenario)
    return scenario


def texture_cells(scenario: Scenario) -> int:
    """The cells of the ground texture a camera of ``scenario`` renders from."""
    route = build_route(scenario.segments)
    w = scenario.world
    _, _, width, height = ground_grid(route.x_m, route.y_m, w.ground_range_m, w.ground_res_m)
    return width * height


def check_pass_budget(scenario: Scenario, speed_mps: float, speed_key: str,
                      cells: int | None = None) -> None:
    """Refuse (ScenarioError, one line naming the key) a pass at ``speed_mps`` (``speed_key``
    says where it was given) whose estimated memory (:mod:`vtr_cli.sim.budget`) is beyond
    vtr's budget, before any work."""
    cells = texture_cells(scenario) if cells is None else cells
    r, w = scenario.robot, scenario.world
    cost = run_cost(scenario.length_m, scenario.teach.vertex_spacing_m, speed_mps,
                    r.control_rate_hz, cells)
    problem = budget_problem(cost, {
        "texture": (f"[world] ground_res_m = {w.ground_res_m:g} with ground_range_m = "
                    f"{w.ground_range_m:g} around the route",
                    "raise ground_res_m, lower ground_range_m or shorten the route"),
        "steps": (f"[robot] control_rate_hz = {r.control_rate_hz:g} at {speed_key} = "
                  f"{speed_mps:g} m/s over {scenario.length_m:g} m",
                  "raise the speed or lower the rate"),
        "band": (f"[teach] vertex_spacing_m = {scenario.teach.vertex_spacing_m:g} over "
                 f"{scenario.length_m:g} m", "raise the spacing or shorten the route")})
    if problem:
        raise ScenarioError(f"{scenario.source}: {problem}")


def _check_budget(scenario: Scenario) -> None:
    """The teach pass and the slowest repeat within vtr's memory budget."""
    cells = texture_cells(scenario)
    check_pass_budget(scenario, scenario.teach_speed_mps, "[path] teach_speed_mps", cells)
    check_pass_budget(scenario, min(scenario.speeds_mps), "[repeat] speed_mps", cells)


def load_scenario(path: Path) -> Scenario:
    """Read and validate the scenario file at ``path``."""
    text = read_text(path, ScenarioError, "no such scenario file; check the path",
                     what="scenario file")
    return parse_scenario(text, str(path))
