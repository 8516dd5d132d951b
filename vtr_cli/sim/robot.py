"""The simulated skid-steer robot: the plant with the dynamics the controller does not model.

Per control step of ``dt = 1 / control_rate_hz`` the commands (v, omega) enter a pure delay of
``delay_s`` (rounded to whole steps), then the plant is integrated in ``SUBSTEPS`` sub-steps:

- speed follows the delayed speed command times the terrain's ``speed_gain`` with an
  acceleration limit ``accel_mps2``;
- yaw rate: a first-order lag (time constant ``lag_s``) from the delayed yaw-rate command times
  the turning efficiency ``G = yaw_gain * zone yaw_gain / (1 + understeer * v^2)``;
- side slopes (the downhill vector ``d``, |d| = sin(slope)): with ``d_l`` its component along the
  robot's left axis, the robot yaws downhill at
  ``slope_yaw_per_m * d_l * v * (1 + slope_yaw_speed_s_per_m * v)`` rad/s (a heading change per
  metre travelled that grows with speed, as a skid-steer's tracks slip more the faster it goes)
  and slips sideways downhill at ``slope_slip * d_l * v`` m/s.

The yaw-rate lag state is the lagged command; the slope yaw adds on top of it, so it acts at
once. Sideways slip is kept small on purpose: a pure sideways drift cannot be cancelled by the
paper's law (``ILC-NOTES.md``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from vtr_cli.sim.scenario import RobotParams
from vtr_cli.sim.terrain import Terrain

# the simulated clock's time 0 as a log stamp: recorded logs start at a fixed, realistic epoch
STAMP_ORIGIN_NS = 1_700_000_000_000_000_000
SUBSTEPS = 5


@dataclass
class RobotState:
    """True state of the robot in the world frame (m, rad, m/s, rad/s)."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    speed_mps: float = 0.0
    yaw_rate_radps: float = 0.0


class Robot:
    """Integrates the plant one control step at a time."""

    def __init__(self, params: RobotParams, terrain: Terrain, state: RobotState | None = None):
        self.params = params
        self.terrain = terrain
        self.state = state or RobotState()
        self.dt_s = 1.0 / params.control_rate_hz
        n_delay = round(params.delay_s * params.control_rate_hz)
        self._delay: deque[tuple[float, float]] = deque([(0.0, 0.0)] * n_delay)
        self._max_yaw = math.radians(params.max_yaw_rate_dps)

    def place(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Put the robot at rest at a pose (a manual intervention): flushes the command delay."""
        self.state = RobotState(x_m, y_m, yaw_rad)
        self._delay = deque([(0.0, 0.0)] * len(self._delay))

    def step(self, speed_cmd_mps: float, yaw_rate_cmd_radps: float) -> RobotState:
        """Apply one control step of commands and return the new true state."""
        p = self.params
        st = self.state
        w_sat = max(-self._max_yaw, min(self._max_yaw, yaw_rate_cmd_radps))
        self._delay.append((speed_cmd_mps, w_sat))
        v_cmd, w_cmd = self._delay.popleft()
        h = self.dt_s / SUBSTEPS
        alpha = 1.0 if p.lag_s == 0.0 else 1.0 - math.exp(-h / p.lag_s)
        dv_max = p.accel_mps2 * h
        for _ in range(SUBSTEPS):
            ground = self.terrain.at(st.x_m, st.y_m)
            v_target = v_cmd * ground.speed_gain
            st.speed_mps += max(-dv_max, min(dv_max, v_target - st.speed_mps))
            v = st.speed_mps
            gain = p.yaw_gain * ground.yaw_gain / (1.0 + p.understeer * v * v)
            st.yaw_rate_radps += alpha * (gain * w_cmd - st.yaw_rate_radps)
            c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
            d_left = -s * ground.downhill_x + c * ground.downhill_y
            yaw_rate = st.yaw_rate_radps + p.slope_yaw_per_m * d_left * v * (
                1.0 + p.slope_yaw_speed_s_per_m * v
            )
            slip = p.slope_slip * d_left * v
            st.x_m += (v * c - slip * s) * h
            st.y_m += (v * s + slip * c) * h
            st.yaw_rad = math.remainder(st.yaw_rad + yaw_rate * h, math.tau)
        return st
