"""Tuning parameters shared by the simulator, the controller and the stores (with defaults).

Each field's type carries its bounds (annotated_types' ``Ge``, ``Gt``, ``Le``): the one table of
them, which every reader applies (a scenario's sections, ``--params``, ``tuning.json``, a trial
summary's settings; ``vtr_cli.validation.fields_of``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from annotated_types import Ge, Gt, Le

# a robot's (plant's) parameters, wherever one is read (a scenario's [robot], a --params
# [plant], a summary's plant_model): 1000 Hz is past any ground robot's control loop, 5 s of
# delay and 10 s of lag past any teleoperated one, and the convergence check's band grows with
# rate x delay (a summary at 1e6 Hz never finished)
ControlRateHz = Annotated[float, Gt(0.0), Le(1000.0)]
DelayS = Annotated[float, Ge(0.0), Le(5.0)]
LagS = Annotated[float, Ge(0.0), Le(10.0)]
YawGain = Annotated[float, Gt(0.0), Le(5.0)]
Understeer = Annotated[float, Ge(0.0), Le(100.0)]


@dataclass(frozen=True)
class PlantBounds:
    """The plant parameters a summary records (``plant_model``), with their bounds."""

    control_rate_hz: ControlRateHz = 10.0
    delay_s: DelayS = 0.0
    lag_s: LagS = 0.0
    yaw_gain: YawGain = 1.0
    understeer: Understeer = 0.0


def _limits() -> dict[str, tuple[float, float, bool]]:
    from vtr_cli.validation import bounds_of

    return {k: bounds_of(PlantBounds, k) for k in PlantBounds.__dataclass_fields__}


# (minimum, maximum, the minimum excluded) of each plant parameter, from PlantBounds
PLANT_LIMITS: dict[str, tuple[float, float, bool]] = _limits()


@dataclass(frozen=True)
class ControllerParams:
    """Feedback-linearized path tracker (paper eq. 1): gains in 1/s^2 and 1/s."""

    gamma1: Annotated[float, Gt(0.0), Le(100.0)] = 0.3
    gamma2: Annotated[float, Gt(0.0), Le(100.0)] = 1.0
    curvature_ff: bool = True


@dataclass(frozen=True)
class IlcParams:
    """The learning law and its settings (``[ilc]``): the paper's P-type spatial ILC (eqs. 2 and
    3) or one of the other laws; gains per vertex at ``gain_speed_mps``, errors in m and rad."""

    gamma_u: Annotated[float, Ge(0.0), Le(1.0)] = 1.0
    gamma_l: Annotated[float, Ge(0.0), Le(100.0)] = 0.6
    gamma_h: Annotated[float, Ge(0.0), Le(100.0)] = 1.0
    lookahead: Annotated[int, Ge(2), Le(100)] = 5
    # the speed (m/s) gamma_l and lookahead are given at: faster, eq. (2) uses
    # gamma_l * gain_speed_mps / v and lookahead * v / gain_speed_mps vertices, the same law in
    # time (control.ilc.eq2_gains); 0: as given at any speed
    gain_speed_mps: Annotated[float, Ge(0.0), Le(10.0)] = 0.35
    k_ic: Annotated[int, Ge(0), Le(100_000)] = 30
    max_ff_dps: Annotated[float, Gt(0.0), Le(360.0)] = 45.0
    ic_learning_ramp: bool = True
    # a vertex whose error magnitude grew by more than this two trials in a row stops learning
    # for that update (its feedforward is kept); 0 turns the freeze off
    freeze_growth_m: Annotated[float, Ge(0.0)] = 0.01
    # the learning law: a name of control.laws.REGISTRY ("p": the paper's eq. 2)
    law: str = "p"
    # q-filtered: half-amplitude cut-off, cycles per metre
    q_cutoff_cpm: Annotated[float, Gt(0.0)] = 0.5
    # norm-optimal weights: Q on lateral error (1/m^2) and on v sin eH ((s/m)^2), R on the
    # feedforward and S on its change per trial (s^2/rad^2); S large enough that one trial's
    # non-repeating part is not learned whole (docs/design/learning-at-speed.md)
    no_q_lateral: Annotated[float, Ge(0.0)] = 1.0
    no_q_heading: Annotated[float, Ge(0.0)] = 1.0
    no_r: Annotated[float, Ge(0.0)] = 1e-2
    no_s: Annotated[float, Ge(0.0)] = 0.1
    # apply each vertex's feedforward at the speed driven, not only at the speed it was learned
    # at (holding the curvature the robot achieves; vtr_cli/control/feedforward.py)
    speed_schedule: bool = True


@dataclass(frozen=True)
class TeachParams:
    """When the teach pass makes a new vertex."""

    vertex_spacing_m: float = 0.2
    vertex_rotation_deg: float = 3.5


@dataclass(frozen=True)
class SpeedAuto:
    """``--speed auto``: the paper's experiment 2 done by vtr. Trial 1 runs at ``start_mps``
    (None: the teach pass's speed); each later trial raises the last one's speed by
    ``step_mps`` if that trial stayed within ``max_lateral_error_m`` without interventions,
    lowers it by a step if it intervened or exceeded the bound by half again, and holds it
    otherwise; never above ``max_mps``."""

    start_mps: float | None = None
    step_mps: float = 0.1
    max_lateral_error_m: float = 0.25
    max_mps: float = 1.0

    def next_speed(self, last: dict | None, start_mps: float) -> float:
        """This trial's speed from the last trial's summary (None for trial 1)."""
        if last is None:
            return min(start_mps, self.max_mps)
        v, err = float(last["speed_mps"]), float(last["max_lateral_error_m"])
        if last.get("interventions", 0) > 0 or err > 1.5 * self.max_lateral_error_m:
            return max(v - self.step_mps, min(start_mps, self.max_mps))
        if err <= self.max_lateral_error_m:
            return min(round(v + self.step_mps, 6), self.max_mps)
        return v
