"""The stereo camera of one simulated pass: that pass's light, exposure and sensor noise.

Every consumer of a pass's images (the recorder of ``vtr sim record`` / ``repeat --record``,
the vision localizer of ``repeat --sim``) takes them from one ``PassCamera``, so a recorded
trial holds exactly the images the closed loop relocalized, and asking twice for one instant
renders once. Glare zones of the scenario blind the camera of repeat passes (not the teach
pass's), so that a stretch without relocalization can be driven reproducibly.
"""

from __future__ import annotations

import numpy as np

from vtr_cli.sim.camera import Lighting, World, stereo_camera
from vtr_cli.sim.drive import STREAM_EXPOSURE, STREAM_NOISE, run_rng
from vtr_cli.sim.robot import RobotState
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import Scenario
from vtr_cli.sim.sun import sun_at
from vtr_cli.sim.terrain import Terrain

GLARE_DN = 250  # a blinded camera sees an almost uniform, saturated image


class PassCamera:
    """Renders the pair at a robot state for pass ``trial`` (0: the teach pass), in the light
    of the pass's hour: the scenario's ``[light]`` for the trial, or ``time_of_day_h`` (solar
    hours, ``--time-of-day``); an hour outside daylight raises ScenarioError here, before any
    work."""

    def __init__(self, scenario: Scenario, trial: int, time_of_day_h: float | None = None):
        light = scenario.light
        self.time_of_day_h = light.hour_for_trial(trial, time_of_day_h, scenario.source)
        self.sun = sun_at(light.latitude_deg, light.day_of_year, self.time_of_day_h)
        route = build_route(scenario.segments)
        world = World(route, scenario.world)
        self.camera = stereo_camera(world, scenario.camera, Lighting(world, self.sun))
        # glare zones are what the teach pass did not see: they blind repeat passes only
        self._glare = Terrain(route, scenario.zones) if trial > 0 else None
        exp = run_rng(scenario, trial, STREAM_EXPOSURE)
        j = scenario.camera.exposure_jitter
        self.gain = 1.0 if trial == 0 else 1.0 + j * exp.uniform(-1.0, 1.0)
        self.offset = 0.0 if trial == 0 else 60.0 * j * exp.uniform(-1.0, 1.0)
        self.noise = run_rng(scenario, trial, STREAM_NOISE)
        self._last: tuple[int, tuple[np.ndarray, np.ndarray]] | None = None

    def __call__(self, t_s: float, st: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """Left and right images (mono8) at time ``t_s`` of the pass, robot state ``st``; asked
        twice for the same instant, the same pair (one exposure)."""
        key = round(t_s * 1e6)
        if self._last is None or self._last[0] != key:
            pair = self.camera.render_pair(st.x_m, st.y_m, st.yaw_rad, self.noise, self.gain,
                                           self.offset)
            if self._glare is not None and self._glare.glare(st.x_m, st.y_m):
                pair = tuple(np.maximum(p, GLARE_DN) for p in pair)
            self._last = (key, pair)
        return self._last[1]
