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

from vtr_cli.control.tracker import PathController, StepCommand
from vtr_cli.loop.states import Estimate, Localization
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
