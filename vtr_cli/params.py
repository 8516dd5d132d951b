"""Tuning parameters shared by the simulator, the controller and the stores (with defaults)."""

from __future__ import annotations

from dataclasses import dataclass

# the bounds of a robot's (plant's) parameters, (minimum, maximum, must be > 0), wherever one
# is read (a scenario's [robot], a --params [plant], a summary's plant_model): 1000 Hz is past
# any ground robot's control loop, 5 s of delay and 10 s of lag past any teleoperated one, and
# the convergence check's band grows with rate x delay (a summary at 1e6 Hz never finished)
PLANT_LIMITS: dict[str, tuple[float, float, bool]] = {
    "control_rate_hz": (0.0, 1000.0, True), "delay_s": (0.0, 5.0, False),
    "lag_s": (0.0, 10.0, False), "yaw_gain": (0.0, 5.0, True),
    "understeer": (0.0, 100.0, False)}


@dataclass(frozen=True)
class ControllerParams:
    """Feedback-linearized path tracker (paper eq. 1): gains in 1/s^2 and 1/s."""

    gamma1: float = 0.3
    gamma2: float = 1.0
    curvature_ff: bool = True


@dataclass(frozen=True)
class IlcParams:
    """The learning law and its settings (``[ilc]``): the paper's P-type spatial ILC (eqs. 2 and
    3) or one of the other laws; gains per vertex at ``gain_speed_mps``, errors in m and rad."""

    gamma_u: float = 1.0
    gamma_l: float = 0.6
    gamma_h: float = 1.0
    lookahead: int = 5
    # the speed (m/s) gamma_l and lookahead are given at: faster, eq. (2) uses
    # gamma_l * gain_speed_mps / v and lookahead * v / gain_speed_mps vertices, the same law in
    # time (control.ilc.eq2_gains); 0: as given at any speed
    gain_speed_mps: float = 0.35
    k_ic: int = 30
    max_ff_dps: float = 45.0
    ic_learning_ramp: bool = True
    # a vertex whose error magnitude grew by more than this two trials in a row stops learning
    # for that update (its feedforward is kept); 0 turns the freeze off
    freeze_growth_m: float = 0.01
    # the learning law: a name of control.laws.REGISTRY ("p": the paper's eq. 2)
    law: str = "p"
    q_cutoff_cpm: float = 0.5  # q-filtered: half-amplitude cut-off, cycles per metre
    # norm-optimal weights: Q on lateral error (1/m^2) and on v sin eH ((s/m)^2), R on the
    # feedforward and S on its change per trial (s^2/rad^2); S large enough that one trial's
    # non-repeating part is not learned whole (docs/design/learning-at-speed.md)
    no_q_lateral: float = 1.0
    no_q_heading: float = 1.0
    no_r: float = 1e-2
    no_s: float = 0.1
    # apply each vertex's feedforward at the speed driven, not only at the speed it was learned
    # at (holding the curvature the robot achieves; vtr_cli/control/feedforward.py)
    speed_schedule: bool = True


@dataclass(frozen=True)
class TeachParams:
    """When the teach pass makes a new vertex."""

    vertex_spacing_m: float = 0.2
    vertex_rotation_deg: float = 3.5
