"""The repeat controller: from a pose estimate to a yaw-rate command, one control step at a time.

``omega_cmd = omega_fb + omega_ff(s) + curvature[vertex] * v``, saturated, ``omega_ff(s)`` the
feedforward at the robot's place on the path (linear between vertices), where the errors
fed to omega_fb are taken relative to the desired state of eq. (3) (the start error fades out
over the first ``k_ic`` vertices). The blend's desired heading is the heading of the blended
path itself: eq. (3) fades ``z1 = eL`` and ``z2 = v sin eH`` each on its own, so its desired
state asks for a lateral error falling at ``eL_start / blend length`` per metre while asking
for no heading towards the path, which eq. (1)'s ``z1' = z2`` forbids. The feedback then trails
the fading lateral error by ``gamma2 / gamma1`` seconds of it: 3.3 s with the default gains,
0.05 m of a 0.09 m start offset still there at the blend's end at 1.0 m/s (0.018 m at 0.35
m/s), where the start offset, which does not repeat, is beyond what any law can learn. With
the fading's own heading, 0.023 m at 1.0 m/s (0.006 m at 0.35). A feedforward given with the
speeds it was learned at is applied at the speed driven now (``control.feedforward``). The same
class serves the simulator and recorded logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vtr_cli.control.feedback import feedback_yaw_rate
from vtr_cli.control.feedforward import achieved_curvature, feedforward_at, schedulable
from vtr_cli.control.ilc import blend_approach_rad, blend_reference
from vtr_cli.geometry import NearestVertexTracker, planar_errors
from vtr_cli.model.vertices import Vertices
from vtr_cli.params import ControllerParams, IlcParams


@dataclass(frozen=True)
class StepCommand:
    """What the controller computed for one control step (m, rad, rad/s)."""

    vertex: int
    longitudinal_error_m: float
    lateral_error_m: float
    heading_error_rad: float
    ilc_lateral_error_m: float
    ilc_heading_error_rad: float
    omega_fb_radps: float
    omega_ff_radps: float
    omega_curvature_radps: float
    omega_cmd_radps: float


def fed_curvature(vertices: Vertices, controller: ControllerParams) -> np.ndarray:
    """The route curvature (1/m) per vertex that the controller feeds forward (0 when not)."""
    return (vertices.curvature_per_m if controller.curvature_ff
            else np.zeros(len(vertices)))


class PathController:
    """Tracks a taught path with feedback linearization plus a per-vertex feedforward."""

    def __init__(
        self,
        vertices: Vertices,
        controller: ControllerParams,
        ilc: IlcParams,
        omega_ff_radps: np.ndarray,
        max_yaw_rate_radps: float,
        ff_speed_mps: np.ndarray | None = None,
        understeer_s2pm2: float = 0.0,
    ):
        """``ff_speed_mps``: the speed each vertex's feedforward was learned at (NaN or None:
        apply it as is, whatever the speed)."""
        self._x = vertices.x_m.tolist()
        self._y = vertices.y_m.tolist()
        self._yaw = vertices.yaw_rad.tolist()
        curv = fed_curvature(vertices, controller)
        self._curv = curv.tolist()
        ff = np.asarray(omega_ff_radps, dtype=float)
        self._ff = ff.tolist()
        speeds = (np.full(ff.size, np.nan) if ff_speed_mps is None
                  else np.asarray(ff_speed_mps, dtype=float))
        known = schedulable(speeds)
        # per vertex the speed-free form of its feedforward, None where it applies as is
        ach = achieved_curvature(ff, np.where(known, speeds, 1.0), curv, understeer_s2pm2)
        self._achieved = [a if k else None for a, k in zip(ach.tolist(), known.tolist(),
                                                            strict=True)]
        self._understeer = understeer_s2pm2
        self._gains = (controller.gamma1, controller.gamma2)
        self._ilc = ilc
        self._dist = vertices.distance_m.tolist()
        self._ff_bound = math.radians(ilc.max_ff_dps)
        self._max_w = max_yaw_rate_radps
        self._nearest = NearestVertexTracker(vertices.x_m, vertices.y_m)
        # the trial's first vertex, its errors and the heading of the eq. (3) blend's path
        self._start: tuple[int, float, float, float] | None = None
        self.last_vertex = len(self._x) - 1

    def errors(self, x_m: float, y_m: float, yaw_rad: float) -> tuple[int, float, float, float]:
        """Nearest vertex (windowed search) and the errors of the pose relative to it."""
        i = self._nearest.update(x_m, y_m)
        e = planar_errors(x_m, y_m, yaw_rad, self._x[i], self._y[i], self._yaw[i])
        return i, e.longitudinal_error_m, e.lateral_error_m, e.heading_error_rad

    def relocate(self, vertex: int) -> None:
        """Restart the nearest-vertex search at ``vertex`` (after an intervention)."""
        self._nearest.reset(vertex)

    def vertex_pose(self, vertex: int) -> tuple[float, float, float]:
        return self._x[vertex], self._y[vertex], self._yaw[vertex]

    def command(
        self, vertex: int, lon_m: float, lat_m: float, head_rad: float, speed_mps: float
    ) -> StepCommand:
        """The yaw-rate command for errors measured at ``vertex`` while driving at ``speed_mps``.

        The first call fixes the trial's first vertex and start errors for the initial-condition
        blend of eq. (3), counted from that vertex (a log may start anywhere on the route), and
        the blend's approach angle: the start lateral error over the blend's length. The
        feedforward, applied at this speed, is bounded to +-``max_ff_dps`` like the learned one.
        """
        if self._start is None:
            end = min(vertex + self._ilc.k_ic, self.last_vertex)
            approach = blend_approach_rad(lat_m, self._dist[end] - self._dist[vertex])
            self._start = (vertex, lat_m, head_rad, approach)
        first, lat0, head0, approach = self._start
        ref_l, ref_h = blend_reference(vertex - first, lat0, head0, approach, self._ilc.k_ic)
        e_l, e_h = lat_m - ref_l, head_rad - ref_h
        fb = feedback_yaw_rate(e_l, e_h, speed_mps, *self._gains)
        ff = self._feedforward(vertex, lon_m, speed_mps)
        curv = self._curv[vertex] * speed_mps
        cmd = max(-self._max_w, min(self._max_w, fb + ff + curv))
        return StepCommand(vertex, lon_m, lat_m, head_rad, e_l, e_h, fb, ff, curv, cmd)

    def _feedforward(self, vertex: int, lon_m: float, speed_mps: float) -> float:
        """The feedforward at the robot's place on the path: linear between the nearest vertex's
        and its neighbour's (on the side of ``lon_m``), at this speed, bounded. Held per
        nearest vertex instead, it was sampled by the control steps: at 1.0 m/s a 0.2 m vertex
        spans two steps, and a step's shift in when the robot crosses from one vertex to the
        next (set by the trial's start) shifted the applied feedforward by half a vertex, a
        change from trial to trial that no law can learn (the same memory driven 20 times on
        the winding route: 0.020 m spread past a bend held, 0.004 m interpolated)."""
        ff = self._ff_at(vertex, speed_mps)
        j = vertex + (1 if lon_m >= 0.0 else -1)
        if 0 <= j <= self.last_vertex:
            gap = abs(self._dist[j] - self._dist[vertex])
            w = min(abs(lon_m) / gap, 1.0) if gap > 0.0 else 0.0
            ff += w * (self._ff_at(j, speed_mps) - ff)
        return max(-self._ff_bound, min(self._ff_bound, ff))

    def _ff_at(self, vertex: int, speed_mps: float) -> float:
        """Vertex ``vertex``'s feedforward applied at ``speed_mps`` (the speed schedule)."""
        ach = self._achieved[vertex]
        return (self._ff[vertex] if ach is None else
                feedforward_at(ach, speed_mps, self._curv[vertex], self._understeer))

