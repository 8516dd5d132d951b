"""Vision in the simulator's loop: each control step renders the stereo pair from the true pose
and relocalizes it against the map's keyframes (``vtr repeat --sim ... --localization vision``).

The map must have been taught (``vtr teach LOG``) from a log that ``vtr sim record`` made of the
same scenario: the simulator is deterministic, so driving the teach pass again gives the true
pose of every vertex, against which the true errors (and the localization error) are measured.
"""

from __future__ import annotations

import numpy as np

from vtr_cli.errors import LocalizationError
from vtr_cli.logs.calib import Rectifier
from vtr_cli.model.camera import StereoCalibration
from vtr_cli.model.localization import MAX_PRIOR_JUMP_M
from vtr_cli.model.vertices import Vertices
from vtr_cli.sim.camera import sim_calibration
from vtr_cli.sim.drive import drive_teach
from vtr_cli.sim.passcam import PassCamera
from vtr_cli.sim.robot import STAMP_ORIGIN_NS, RobotState
from vtr_cli.sim.scenario import Scenario
from vtr_cli.store.experiences import NOT_RELOCALIZED
from vtr_cli.store.mapstore import VtrMap
from vtr_cli.vision.features import StereoFeatures
from vtr_cli.vision.reloc import ExperienceCollector, Relocalization, Relocalizer


def true_vertices(scenario: Scenario, vmap: VtrMap) -> Vertices:
    """The true teach-pass poses of a VO-taught map's vertices (by their stamps)."""
    rec = (vmap.info.source or {}).get("recorded_by") or {}
    if rec.get("scenario_sha256") != scenario.sha256 or rec.get("pass") != "teach":
        raise LocalizationError(
            f"{vmap.path}: vision in the simulator needs a map taught from a teach log that "
            f"`vtr sim record {scenario.source}` made; teach one with `vtr teach LOG`")
    poses: dict[int, tuple[float, float, float]] = {}

    def keep(t: float, st: RobotState, v: float, w: float) -> None:
        poses[STAMP_ORIGIN_NS + round(t * 1e9)] = (st.x_m, st.y_m, st.yaw_rad)

    drive_teach(scenario, keep)
    try:
        xyz = [poses[int(s)] for s in vmap.vertices.stamp_ns]
    except KeyError:
        raise LocalizationError(f"{vmap.path}: vertex stamps do not match a teach pass of "
                                f"{scenario.source}") from None
    x, y, yaw = (np.array(c) for c in zip(*xyz, strict=True))
    return Vertices.planar(vmap.vertices.stamp_ns, vmap.vertices.distance_m, x, y, yaw)


class VisionLocalizer:
    """Renders the pair at the true pose (this trial's exposure and noise) and relocalizes it;
    with ``experiences`` (> 0) against the map's experiences too, collecting what the trial saw
    (``collector``) and which keyframe localized each step (``experience_at``)."""

    def __init__(self, vmap: VtrMap, camera: PassCamera, experiences: int = 0):
        cam = vmap.info.camera or {}
        c = cam.get("calibration")
        if vmap.keyframes is None or c is None:
            raise LocalizationError(f"{vmap.path}: the map has no keyframes; teach it from a "
                                    "stereo log for --localization vision")
        # the right cx as taught (a map without it: the left's), as a log repeat's pair has it
        self.cal = StereoCalibration(c["width"], c["height"], c["fx_px"], c["fy_px"], c["cx_px"],
                                     c["cy_px"], c["baseline_m"], "map",
                                     cx_right_px=c.get("cx_right_px"))
        params = camera.camera.params
        self.rectify = None
        if params.model == "equidistant":  # a fisheye pair: rectified as teach rectified it
            cal = sim_calibration(params, c.get("rectified_fov_deg"))
            if abs(cal.fx_px - self.cal.fx_px) > 1e-6 * self.cal.fx_px:
                raise LocalizationError(f"{vmap.path}: taught at rectified fx {self.cal.fx_px:.2f}"
                                        f" px, the scenario's fisheye gives {cal.fx_px:.2f} px")
            self.rectify = Rectifier(cal)
        T_base_cam = np.asarray(cam["T_base_camera"], dtype=float).reshape(4, 4)
        self.camera = camera
        self.features = StereoFeatures(self.cal)
        self.reloc = Relocalizer(vmap, self.cal, T_base_cam,
                                 experiences=vmap.experiences if experiences > 0 else None)
        self.collector = ExperienceCollector(vmap, T_base_cam) if experiences > 0 else None
        self._used: dict[int, int] = {}  # step time (us) -> the keyframe that localized it

    def __call__(self, t_s: float, st: RobotState, vertex: int, prior: np.ndarray | None = None,
                 prior_jump_m: float = MAX_PRIOR_JUMP_M, neighbours: int | None = None,
                 stride: int = 1) -> Relocalization | None:
        """The relocalization of the pair seen at ``st`` against ``vertex`` and its
        ``neighbours`` (every ``stride``-th; ``Relocalizer.localize``), gated by the loop's
        prediction (``prior``, ``prior_jump_m``: the ``control.deadreckon.PredictionGate``
        that log repeats apply too)."""
        left, right = self.camera(t_s, st)
        if self.rectify is not None:
            left, right = self.rectify(left, right)
        pts = self.reloc.corrected(self.features(left, right))  # at the map's offset
        r = self.reloc.localize(pts, vertex, neighbours, stride=stride, prior=prior,
                                prior_jump_m=prior_jump_m)
        if r is not None:
            self._used[round(t_s * 1e6)] = r.experience
            if self.collector is not None:
                self.collector.offer(pts, r)
        return r

    def experience_at(self, time_s) -> np.ndarray:
        """The step table's ``experience_id`` of steps at ``time_s``."""
        return np.array([self._used.get(round(t * 1e6), NOT_RELOCALIZED) for t in time_s],
                        dtype=np.int64)
