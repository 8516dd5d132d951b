"""Carrying a pose estimate over steps without a fix: one rule for the simulator and for logs
(applied by the localization state machine, ``vtr_cli.loop.states``).

Between two relocalizations the estimate is the last fix's map pose moved on by the motion
measured since (wheel odometry, or visual odometry against the fixed frame), for at most
``MAX_DEAD_RECKON_M`` of motion and ``MAX_DEAD_RECKON_S`` of time; the errors are then taken
to the vertex nearest that pose (so the vertex advances and a curve does not show as a
lateral error). Beyond the limits the robot is lost. Poses are planar ``(x_m, y_m, yaw_rad)``.

``MotionEstimate`` keeps the last estimate with its own time, so that a velocity between two
estimates separated by frames without one is their motion over *their* time, not over one
frame's (a log that lost 4 frames then showed 5 frames of motion over one frame's dt).
``PredictionGate`` turns it into the pose a relocalization must agree with, for both loops.
"""

from __future__ import annotations

import math

import numpy as np

from vtr_cli.geometry import Pose2, T_planar, compose_planar, planar, relative_planar
from vtr_cli.model.localization import MAX_PRIOR_JUMP_M

MAX_DEAD_RECKON_M = 1.0
MAX_DEAD_RECKON_S = 2.0

# the prediction (the last estimate moved on at its velocity) is off by at most half the
# acceleration times the time since squared: 5 m/s^2 is half a g, a car braking hard, beyond
# any field robot; a relocalization farther than MAX_PRIOR_JUMP_M plus that is rejected
MAX_ACCEL_MPS2 = 5.0


class DeadReckoner:
    """The last fix (its time and map pose) and the limits of carrying it on."""

    def __init__(self) -> None:
        self.t_s: float | None = None
        self.pose: Pose2 | None = None

    def fixed(self, t_s: float, pose: Pose2) -> None:
        """A relocalization at ``t_s`` put the robot at ``pose``."""
        self.t_s, self.pose = t_s, pose

    def lose(self) -> None:
        """No fix to carry on (lost, or the robot was moved by hand)."""
        self.t_s = self.pose = None

    def expired(self, t_s: float) -> bool:
        """No fix, or too long ago to carry on at ``t_s``."""
        return self.t_s is None or t_s - self.t_s > MAX_DEAD_RECKON_S

    def carry(self, t_s: float, motion: Pose2 | None) -> Pose2 | None:
        """The map pose at ``t_s`` from the fix and the ``motion`` measured since (None: no
        measurement), or None when there is no fix or a limit is passed."""
        if motion is None or self.expired(t_s) or \
                math.hypot(motion[0], motion[1]) > MAX_DEAD_RECKON_M:
            return None
        return compose_planar(self.pose, motion)


class MotionEstimate:
    """The velocity of the estimate in the map (vx, vy in m/s, yaw rate in rad/s) between
    estimates, each over the time between them."""

    def __init__(self) -> None:
        self.t_s: float | None = None
        self.pose: Pose2 | None = None
        self.velocity: Pose2 = (0.0, 0.0, 0.0)

    def update(self, t_s: float, pose: Pose2) -> Pose2:
        """Take a new estimate; return the velocity since the last one (unchanged when the
        time has not moved on)."""
        if self.pose is not None and t_s > self.t_s:
            dt = t_s - self.t_s
            self.velocity = ((pose[0] - self.pose[0]) / dt, (pose[1] - self.pose[1]) / dt,
                             math.remainder(pose[2] - self.pose[2], math.tau) / dt)
        self.t_s, self.pose = t_s, pose
        return self.velocity

    def predict(self, t_s: float) -> Pose2 | None:
        """Where the estimate is expected at ``t_s`` (None before the first)."""
        if self.pose is None:
            return None
        dt = t_s - self.t_s
        vx, vy, w = self.velocity
        return self.pose[0] + vx * dt, self.pose[1] + vy * dt, self.pose[2] + w * dt


class PredictionGate:
    """The gate a relocalization must pass, one rule for logs and the simulator: a fix must
    agree with the pose predicted from the last estimate.

    Once two fixes in a row give a velocity (``MotionEstimate``), :meth:`prior` is the last
    estimate moved on at it, and a fix is accepted within ``MAX_PRIOR_JUMP_M`` plus
    ``0.5 * MAX_ACCEL_MPS2 * dt**2`` (m; dt, s, since that estimate) and reloc's
    ``MAX_PRIOR_TURN_RAD`` of it; before that, no prior. Dead-reckoned estimates keep the gate
    armed (their motion is measured, by odometry or VO, so a wrong match refused once is
    refused at the next step too); a step without an estimate (a frozen frame, the robot
    waiting for a first fix) changes nothing; :meth:`lose` disarms it until two fixes again,
    as at the start, since nothing measured links the estimate before a loss to the fix a
    search finds after it (the velocity over the loss is still taken by ``update``). Why: a
    view that only looks like one further along the route must not become a fix."""

    def __init__(self) -> None:
        self.motion = MotionEstimate()
        self.fixes_in_a_row = 0

    def prior(self, t_s: float, T_map_vertex: np.ndarray, predicted: Pose2 | None
              ) -> tuple[np.ndarray | None, float]:
        """``Relocalizer.localize``'s ``prior`` (T_vertex_base predicted at ``t_s`` relative to
        the vertex at ``T_map_vertex``; None while no velocity is to be trusted) and
        ``prior_jump_m`` (m). ``predicted``: ``motion.predict(t_s)``, which the caller has
        already (once a step: the vertex the frame is tried at is chosen by it)."""
        if predicted is None or self.fixes_in_a_row < 2:
            return None, MAX_PRIOR_JUMP_M
        return (T_planar(relative_planar(planar(T_map_vertex), predicted)),
                MAX_PRIOR_JUMP_M + 0.5 * MAX_ACCEL_MPS2 * (t_s - self.motion.t_s) ** 2)

    def lose(self) -> None:
        """The robot is lost: no prior until two fixes have given a velocity again."""
        self.fixes_in_a_row = 0

    def update(self, t_s: float, pose: Pose2, fixed: bool) -> Pose2:
        """Take the estimate at ``t_s`` (``fixed``: a relocalization, else dead-reckoned);
        return the velocity since the last one (``MotionEstimate.update``)."""
        self.fixes_in_a_row += fixed
        return self.motion.update(t_s, pose)
