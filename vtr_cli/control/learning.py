"""The trial-to-trial update, pure: a trial's step table and the memory it applied in, the next
memory and the update's figures out (no files, no logging). ``vtr repeat`` stores what this
returns; ``vtr ilc check`` recomputes the same check from a stored trial.

Per vertex (``control.ilc.vertex_errors``) the errors the ILC learns from are the steps'
``ilc_*`` errors, except where a step must not teach:
- lost steps (NaN): the vertices passed while lost keep their feedforward;
- the steps from an operator's intervention until the robot is back on the path at the
  commanded speed (``recovering_steps``): what it does while it is put back at rest and
  accelerates again does not repeat, and learned it would be taught as if it were the route.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from vtr_cli.control.convergence import ConvergenceCheck, check_update
from vtr_cli.control.feedforward import rescale_feedforward, schedulable
from vtr_cli.control.ilc import growing_vertices, passed_while_lost, start_vertex, vertex_errors
from vtr_cli.control.laws import apply_law, law_named
from vtr_cli.control.lifted import PlantModel, lifted_band, linearization, start_response
from vtr_cli.control.tracker import fed_curvature
from vtr_cli.model.memory import Memory
from vtr_cli.model.vertices import Vertices
from vtr_cli.params import ControllerParams, IlcParams

# after an intervention the robot is back at speed when it drives this fraction of the command
RECOVERED_SPEED_FRACTION = 0.95
STEADY_SPEED_RATIO = 1.05  # trials within 5 % of each other's speed are at a steady speed


def recovering_steps(steps: pd.DataFrame) -> np.ndarray:
    """Mask of the steps from each intervention (included) until the robot is back on the
    path at speed: the operator puts it at rest on the path, so it is back once its speed
    reaches ``RECOVERED_SPEED_FRACTION`` of the speed it drove at before (the commanded speed,
    or less where the terrain slows it: sand). Tables without a commanded speed (from logs)
    have no interventions."""
    status = steps["status"].to_numpy()
    mask = np.zeros(len(steps), dtype=bool)
    if "speed_cmd_mps" not in steps or not (status == "intervention").any():
        return mask
    speed = steps["speed_mps"].to_numpy(dtype=float)
    command = steps["speed_cmd_mps"].to_numpy(dtype=float)
    target = None
    for k, s in enumerate(status):
        if s == "intervention":
            before = speed[k - 1] if k > 0 and np.isfinite(speed[k - 1]) else 0.0
            target = RECOVERED_SPEED_FRACTION * (min(before, command[k]) if before > 0
                                                 else command[k])
        elif target is not None and speed[k] >= target:
            target = None
        mask[k] = target is not None
    return mask


@dataclass(frozen=True)
class TrialErrors:
    """What a trial teaches, per vertex: errors (NaN: nothing to learn from), the speed driven,
    and why vertices keep their feedforward."""

    lateral_error_m: np.ndarray
    heading_error_rad: np.ndarray
    speed_mps: np.ndarray
    lost: np.ndarray  # passed while lost
    recovering: np.ndarray  # passed while recovering from an intervention
    first_vertex: int  # where the trial started (its first measured step)
    start_lateral_error_m: float  # the errors there, which eq. (3)'s blend fades out
    start_heading_error_rad: float


def trial_errors(steps: pd.DataFrame, n: int) -> TrialErrors:
    """The per-vertex errors of a step table, without the steps that must not teach."""
    vertex = steps["vertex"]
    recovering = recovering_steps(steps)
    e_l_steps = steps["ilc_lateral_error_m"].to_numpy(dtype=float)
    e_h_steps = steps["ilc_heading_error_rad"].to_numpy(dtype=float)
    measured = np.flatnonzero(np.isfinite(e_l_steps))
    first = measured[0] if measured.size else None
    lost = passed_while_lost(vertex, e_l_steps, n)
    taught_l = np.where(recovering, np.nan, e_l_steps)
    taught_h = np.where(recovering, np.nan, e_h_steps)
    kept = passed_while_lost(vertex, taught_l, n)
    # a vertex's speed is that of the steps it learns from: at an intervention's vertex the
    # errors are those at speed before it, not those of the steps from rest after (their mean
    # speed stored the update as learned slower, and the next trial scaled it up to the bound).
    # A vertex passed only while recovering keeps its feedforward as applied at the speed it
    # was driven at (the speed of all its steps)
    speed_steps = steps["speed_mps"].to_numpy(dtype=float)
    taught_speed = vertex_errors(vertex, np.where(recovering, np.nan, speed_steps), n)
    speed = np.where(np.isfinite(taught_speed), taught_speed,
                     vertex_errors(vertex, speed_steps, n))
    start = ((float(steps["lateral_error_m"].iloc[first]),
              float(steps["heading_error_rad"].iloc[first])) if first is not None else (0.0, 0.0))
    return TrialErrors(vertex_errors(vertex, taught_l, n), vertex_errors(vertex, taught_h, n),
                       speed, lost, kept & ~lost, start_vertex(vertex, e_l_steps), *start)


def check_trial(distance_m: np.ndarray, errors: TrialErrors, controller: ControllerParams,
                ilc: IlcParams, plant: PlantModel) -> tuple[ConvergenceCheck, np.ndarray,
                                                            tuple[np.ndarray, ...]]:
    """The convergence check of the update about a trial, with the lifted band and the
    linearization (spacing, speed, heading per vertex) it used (the laws need both). A trial
    that measured no error at any vertex (lost throughout) has no update to check: NaN figures
    (not measured), never those about a speed no step measured."""
    lin = linearization(distance_m, errors.speed_mps, errors.heading_error_rad)
    band = lifted_band(*lin, controller, plant)
    if not np.isfinite(errors.lateral_error_m).any():
        return ConvergenceCheck(math.nan, math.nan, distance_m.size, 0), band, lin
    check = check_update(distance_m, lin[1], lin[2], controller, ilc, plant, band,
                         errors.first_vertex)
    return check, band, lin


def repeating_errors(errors: TrialErrors, lin: tuple[np.ndarray, ...],
                     controller: ControllerParams, ilc: IlcParams,
                     plant: PlantModel) -> tuple[np.ndarray, np.ndarray]:
    """What norm-optimal learns from: the trial's per-vertex errors less the lifted model's
    free response to the trial's start (``lifted.start_response``, the paper's ``z0``). The
    start offset is drawn anew each trial; at 1.0 m/s its transient outlasts eq. (3)'s blend
    (0.014 m past it from a 0.06 m offset on a straight route), and a law that fits the last
    trial exactly learned it, to meet the next trial's other offset with it. The P-type laws
    correct a part of the error per trial and fade in with the blend (``ic_learning_ramp``)."""
    z_l, z_h = start_response(*lin, errors.first_vertex, errors.start_lateral_error_m,
                              errors.start_heading_error_rad, ilc.k_ic, controller, plant)
    return errors.lateral_error_m - z_l, errors.heading_error_rad - z_h


@dataclass(frozen=True)
class TrialUpdate:
    """The next memory and the figures of the update that made it."""

    memory: Memory
    check: ConvergenceCheck
    errors: TrialErrors
    frozen: np.ndarray
    refused: bool

    def figures(self) -> dict:
        """The update's fields of a trial's summary."""
        return {"vertices_kept_while_lost": int(self.errors.lost.sum()),
                "vertices_kept_after_interventions": int(self.errors.recovering.sum()),
                "vertices_frozen": int(self.frozen.sum()),
                **self.check.to_dict(),
                "update_refused": bool(self.refused)}


def update(previous: Memory, trial: int, steps: pd.DataFrame, vertices: Vertices,
           controller: ControllerParams, ilc: IlcParams, plant: PlantModel, *, learn: bool,
           safe: bool, history_m: list[np.ndarray], speeds_mps: list[float]) -> TrialUpdate:
    """The memory after ``trial`` (its ``steps``, driven with ``previous`` applied).

    ``history_m``: the per-vertex lateral errors of the trials before (up to two, oldest
    first) and ``speeds_mps`` their speeds and this trial's: vertices whose error grew two
    trials in a row at a steady speed are frozen (errors that grow because the speed was
    raised are not learning going wrong; an unknown speed is not a steady one). ``learn``
    False keeps the memory; ``safe`` refuses an update the check calls divergent.
    """
    n = len(vertices)
    errors = trial_errors(steps, n)
    steady = (bool(np.all(np.isfinite(speeds_mps)))
              and max(speeds_mps) <= STEADY_SPEED_RATIO * min(speeds_mps))
    kept = errors.lost | errors.recovering
    frozen = (growing_vertices([*history_m, errors.lateral_error_m], ilc.freeze_growth_m)
              if steady else np.zeros(n, dtype=bool)) & ~kept
    distance = vertices.distance_m
    check, band, lin = check_trial(distance, errors, controller, ilc, plant)
    refused = learn and check.diverges and safe
    learned, learned_at = previous.omega_ff_radps, previous.speed_mps
    if learn and not refused:
        # the update starts from the feedforward as this trial applied it (at its speed)
        base, now = previous.omega_ff_radps, errors.speed_mps
        if ilc.speed_schedule:
            base = rescale_feedforward(base, learned_at, now, fed_curvature(vertices, controller),
                                       plant.understeer)
            learned_at = np.where(schedulable(now), now, learned_at)
        e_l, e_h = (repeating_errors(errors, lin, controller, ilc, plant)
                    if law_named(ilc.law).repeating_errors else
                    (errors.lateral_error_m, errors.heading_error_rad))
        learned = apply_law(base, e_l, e_h, ilc, kept | frozen, distance, lin[1], band,
                            errors.first_vertex)
    memory = Memory(previous.map_id, trial, learned, errors.lateral_error_m,
                    errors.heading_error_rad, learned_at, ilc.law, dataclasses.asdict(ilc))
    return TrialUpdate(memory, check, errors, frozen, refused)
