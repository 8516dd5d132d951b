"""The one step loop of a repeat: a frame source localizes each step, the path controller and
the ILC feedforward give the command, a plant applies it (or, for a recorded log, has applied
its own), and the step row is built here alone.

A plant (the simulated robot, or the robot that drove a recorded log) is the loop's clock: it
yields the steps (``Step``) until the run ends, measures the speed, applies a command, decides
what a step without a pose does (the simulator's robot stands while it waits for a first fix
and is stopped when lost; a log plays on) and fills its own columns of the row. A source
(``Source``) turns a step into an ``Estimate``: by the explicit localization state machine of
``vtr_cli.loop.states`` (a log's frames, the simulator's rendered pairs), or the simulator's
truth plus noise.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vtr_cli.control.tracker import PathController, StepCommand
from vtr_cli.loop.states import DEAD_RECKONED, LOCALIZED, Estimate, Localization
from vtr_cli.loop.steps import StepRow
from vtr_cli.store.experiences import NOT_RELOCALIZED


@dataclass(frozen=True)
class Step:
    """One step of the loop at ``t_s`` (s since the run's start): the source's ``frame`` (a
    log's stereo points; the simulator's true state), whether it is frozen (``stale``), the
    vertex the robot was put down at this step (``placed``, an intervention) and the plant's
    own record of the step (``plant``: the truth, the log's stamp)."""

    t_s: float
    frame: object = None
    stale: bool = False
    placed: int | None = None
    plant: dict = field(default_factory=dict)


class Plant(Protocol):
    """The robot the loop drives (or that drove the log)."""

    def steps(self) -> Iterator[Step]:
        """The run's steps, until it ends (the route's end, a time limit, the log's end)."""

    def speed(self, step: Step, est: Estimate) -> tuple[float, float]:
        """The measured speed (m/s): the row's, and the one the command is computed at."""

    def act(self, step: Step, command: StepCommand | None, est: Estimate) -> bool:
        """Apply ``command`` (None: the step has no pose); False ends the run."""

    def fields(self, step: Step, vertex: int, est: Estimate) -> dict:
        """The plant's columns of the step's row (its status may override the estimate's)."""


class Source(Protocol):
    """What localizes a step."""

    def observe(self, step: Step) -> Estimate:
        """The step's estimate: a map pose, or the errors themselves (``errors``)."""


@dataclass(frozen=True)
class Truth(Estimate):
    """An estimate given as errors (vertex, longitudinal m, lateral m, heading rad)."""

    errors: tuple[int, float, float, float] = (0, 0.0, 0.0, 0.0)


def drive(plant: Plant, source: Source, ctl: PathController, distance_m,
          localization: Localization | None = None) -> list[StepRow]:
    """Run the loop: per step, the source's estimate, the controller's command at the
    plant's speed, the row; ``localization`` (the source's ``states.Localization``, if any) is
    told where the robot is put down and the vertex of each estimate. ``distance_m``: the
    vertices' distance along the path (m). Returns the rows in step order."""
    rows: list[StepRow] = []
    for step in plant.steps():
        if step.placed is not None and localization is not None:
            localization.place(step.t_s, step.placed)
        est = source.observe(step)
        if isinstance(est, Truth):
            vertex, lon, lat, head = est.errors
        elif est.pose is None:
            vertex = localization.vertex
            own = plant.fields(step, vertex, est)
            rows.append(StepRow(len(rows), step.t_s, vertex, float(distance_m[vertex]),
                                own.pop("status", est.status), **own))
            if not plant.act(step, None, est):
                break
            continue
        else:
            vertex, lon, lat, head = ctl.errors(*est.pose)
            localization.vertex = vertex
        speed, at_speed = plant.speed(step, est)
        c = ctl.command(vertex, lon, lat, head, at_speed)
        own = plant.fields(step, vertex, est)
        rows.append(StepRow(
            len(rows), step.t_s, vertex, float(distance_m[vertex]) + c.longitudinal_error_m,
            own.pop("status", est.status), c.longitudinal_error_m, c.lateral_error_m,
            c.heading_error_rad, speed,
            c.omega_fb_radps, c.omega_ff_radps, c.omega_cmd_radps, c.ilc_lateral_error_m,
            c.ilc_heading_error_rad, est.inliers,
            experience_id=getattr(est.fix, "experience", NOT_RELOCALIZED), **own))
        if not plant.act(step, c, est):
            break
    return rows


def completed(status, distance_m, route_distance_m, plant_end: bool | None = None) -> bool:
    """Whether a repeat completed the route, the one rule for logs and the simulator: a trial
    that never localized, or did not reach the route's end, did not (it is no trial to learn
    from). ``status``, ``distance_m``: the step table's columns (a step's estimated distance
    along the route, m); ``route_distance_m``: the vertices'.

    Where the plant knows (``plant_end``: the simulator's robot passed the last vertex, True;
    was stopped short, lost or out of time, False), that decides whether the end was reached.
    A log's robot plays to the log's end unseen: the end was reached when a pose the trial
    estimated (localized, or dead-reckoned from a fix) lies within the reach of the last
    vertex, the larger of the route's last vertex gap (a repeat log of the route, at frame
    times of its own, stops up to one frame before the teach log's last frame, the last vertex)
    and the trial's step (the median advance between estimated steps: a teach log whose last
    frame came just after a vertex leaves a last gap a step can jump). Frames lost after such
    a pose do not undo it (the robot was there); a loss that began short of it leaves the
    trial not completed, since nothing measured that the robot got there."""
    estimated = np.isin(np.asarray(status, dtype=object), (LOCALIZED, DEAD_RECKONED))
    if plant_end is not None or not estimated.any():
        return bool(plant_end) and bool(estimated.any())
    route = np.asarray(route_distance_m, dtype=float)
    along = np.asarray(distance_m, dtype=float)[estimated]
    advance = np.diff(along)
    step_m = float(np.median(advance[advance > 0])) if (advance > 0).any() else 0.0
    gap_m = float(route[-1] - route[-2]) if route.size > 1 else 0.0
    return bool((along >= route[-1] - max(gap_m, step_m)).any())
