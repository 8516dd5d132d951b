"""The simulator's vision loop on a stereo rig whose right principal point is not the left's
(map.json ``camera.calibration.cx_right_px``): ``VisionLocalizer`` built its calibration
without it, so every live disparity kept the cx shift and depths were wrong; every other path
(log repeat, teach) carries it. The simulator's rigs have equal cx, so the shifted rig is the
rendered pair with the right image moved by whole pixels: exactly what a right camera whose
cx is that much larger sees (u_r = fx (X - b) / Z + cx_right). Hygiene 6."""

from dataclasses import replace

import numpy as np

from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.model.vertices import Vertices
from vtr_cli.sim.camera import sim_calibration
from vtr_cli.sim.passcam import PassCamera
from vtr_cli.sim.robot import RobotState
from vtr_cli.sim.scenario import parse_scenario
from vtr_cli.sim.vision import VisionLocalizer
from vtr_cli.store.mapstore import load_map, new_map_info, write_map
from vtr_cli.vision.features import StereoFeatures

SHIFT_PX = 8  # the right camera's cx this much larger than the left's
# the refinement's sub-pixel noise (as tests/logs/test_calib_cx_right.py: median 0.05 px,
# any point 0.25 px, a fifth of the 1.0 px row tolerance): the shift is whole pixels, so only
# the pyramid levels' resampling of the moved image differs
MEDIAN_PX, MAX_PX = 0.05, 0.25


def disparities(pts, fb: float) -> dict:
    """Each point's disparity (px) by its left image position."""
    return {tuple(uv): fb / z for uv, z in zip(pts.uv.tolist(), pts.xyz[:, 2], strict=True)}


def test_a_shifted_simulated_rig_triangulates_right(tmp_path):
    sc = parse_scenario(SMALL_SCENARIO)
    cal = sim_calibration(sc.camera)
    shifted = replace(cal, cx_right_px=cal.cx_px + SHIFT_PX)
    s = np.array([0.0, 0.2])
    v = Vertices.planar(np.array([0, 1]) * 10**9, s, s, 0 * s, 0 * s)
    kf = Keyframe(np.zeros((1, 2), np.float32), np.zeros((1, 32), np.uint8),
                  np.ones((1, 3), np.float32))
    camera = {"calibration": shifted.to_dict(), "T_base_camera": np.eye(4).ravel().tolist()}
    write_map(tmp_path / "m", replace(new_map_info({"kind": "test"}, v, 0.2, 3.5),
                                      camera=camera), v, keyframes=[kf, kf])
    cam = PassCamera(sc, 0)
    loc = VisionLocalizer(load_map(tmp_path / "m"), cam)
    left, right = cam(0.0, RobotState(0.0, 0.0, 0.0))
    moved = np.zeros_like(right)
    moved[:, SHIFT_PX:] = right[:, :-SHIFT_PX]  # cx_right + SHIFT_PX
    fb = cal.fx_px * cal.baseline_m
    truth = disparities(StereoFeatures(cal, parallel=False)(left, right), fb)
    seen = disparities(loc.features(left, moved), fb)
    both = truth.keys() & seen.keys()
    # the same scene points, most of them (the moved image loses SHIFT_PX of 640 columns):
    # the comparison is over the scene, not a handful
    assert len(both) >= 0.5 * len(truth)
    err = np.abs([seen[k] - truth[k] for k in both])
    assert np.median(err) <= MEDIAN_PX and err.max() <= MAX_PX, (np.median(err), err.max())
