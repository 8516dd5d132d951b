"""A feedforward learned at one speed, applied at another.

A trial's feedforward is right for the speed it was learned at: a yaw rate is a curvature times
a speed, and a skid-steer turns less of its command the faster it goes (understeer, the robot's
turning efficiency ``G(v) = yaw_gain / (1 + understeer v^2)``). Held as a yaw rate, a memory
learned at 0.93 m/s leaves a turn at 1.0 m/s short by 15 % of its feedforward: a law that
corrects fully for the last trial (norm-optimal) then trails the speed ramp of ``--speed auto``
by one whole step every trial.

So each vertex's feedforward is stored with the speed it was learned at (the memory's
``speed_mps``) and applied as the *curvature the robot achieves*, held constant: the command
curvature ``kappa + omega_ff / v`` (``kappa``: the route's curvature when the controller feeds
it forward, else 0) divided by ``1 + understeer v^2`` is the same at the learning speed and at the
speed now driven. With ``understeer = 0`` this is a feedforward that scales with speed.
"""

from __future__ import annotations

import numpy as np

# below this learning speed (m/s: the robot starting from rest) a feedforward is applied as is
MIN_SCHEDULE_SPEED_MPS = 0.1


def achieved_curvature(omega_ff_radps, speed_mps, curvature_per_m, understeer_s2pm2: float):
    """What a feedforward learned at ``speed_mps`` asks of the robot, in a speed-free form:
    the curvature the robot achieves (1/m, up to its constant gain). Floats or arrays."""
    command = curvature_per_m + omega_ff_radps / speed_mps
    return command / (1.0 + understeer_s2pm2 * speed_mps ** 2)


def feedforward_at(achieved, speed_mps, curvature_per_m, understeer_s2pm2: float):
    """The feedforward yaw rate (rad/s) that achieves ``achieved`` at ``speed_mps``."""
    return speed_mps * (achieved * (1.0 + understeer_s2pm2 * speed_mps ** 2) - curvature_per_m)


def schedulable(speed_mps: np.ndarray) -> np.ndarray:
    """Mask of the vertices whose learning speed is known and high enough to schedule from."""
    v = np.asarray(speed_mps, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.isfinite(v) & (v >= MIN_SCHEDULE_SPEED_MPS)


def rescale_feedforward(omega_ff_radps: np.ndarray, from_speed_mps: np.ndarray,
                        to_speed_mps: np.ndarray, curvature_per_m: np.ndarray,
                        understeer_s2pm2: float) -> np.ndarray:
    """Per vertex, the feedforward learned at ``from_speed_mps`` as it applies at
    ``to_speed_mps``; vertices where either speed is unknown (NaN) or too low keep theirs."""
    omega = np.asarray(omega_ff_radps, dtype=float)
    ok = schedulable(from_speed_mps) & schedulable(to_speed_mps)
    v0 = np.where(ok, from_speed_mps, 1.0)
    v1 = np.where(ok, to_speed_mps, 1.0)
    out = feedforward_at(achieved_curvature(omega, v0, curvature_per_m, understeer_s2pm2), v1,
                         curvature_per_m, understeer_s2pm2)
    return np.where(ok, out, omega)
