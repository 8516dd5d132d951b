"""The simulator's fisheye pair (``[camera] model = "equidistant"``): its images agree with the
CameraInfo it records, and teach and relocalization on a rendered fisheye log meet the pinhole
pair's bars against the simulator's truth."""

import math
import os
import shutil
from dataclasses import replace

import cv2
import numpy as np
import pytest

from tests.helpers.logs import truth_at
from tests.helpers.paths import EXP1
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.commands.record import RecordConfig, record
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.errors import ScenarioError
from vtr_cli.logs.calib import Rectifier
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import StereoOptions, detect_stereo, resolve_calibration
from vtr_cli.sim.camera import StereoCamera, World, sim_calibration
from vtr_cli.sim.passcam import PassCamera
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import load_scenario
from vtr_cli.store.mapstore import load_map

# a wide pair: 640x480 at 350 px/rad sees 2 x 52 deg across, its corners outside the lens's
# 60 deg image circle; a T265-like lens distortion
FULL = os.environ.get("VTR_TEST_ALL") == "1"
FISHEYE = ('[camera]\nmodel = "equidistant"\nfx_px = 350\n'
           'distortion = [-0.0063, 0.0412, -0.0388, 0.0068]\n')
# rectified at 80 deg (fx 381 px), about the pinhole pair's 400 px: VO's accuracy follows the
# rectified resolution (experiment 1 at 10 Hz: pinhole fx 400: 0.33 %, fx 320: 0.45 %)
STEREO = StereoOptions(rectified_fov_deg=80.0)


def _drift(log, map_dir):
    """Position error of the last vertex against the truth, and the distance travelled (m)."""
    v = load_map(map_dir).vertices
    truth = truth_at(log, v.stamp_ns)
    dist = sum(np.linalg.norm(truth[i + 1][:3, 3] - truth[i][:3, 3]) for i in range(len(v) - 1))
    est = v.T_map_vertex(len(v) - 1)
    yaw = math.degrees(math.atan2(est[1, 0], est[0, 0])
                       - math.atan2(truth[-1][1, 0], truth[-1][0, 0]))
    return float(np.linalg.norm(est[:3, 3] - truth[-1][:3, 3])), dist, yaw


def test_rectified_fisheye_render_is_the_pinhole_render(tmp_path):
    """The fisheye image rectified through its recorded calibration is, patch by patch, where the
    pinhole renderer draws the same view at the rectified intrinsics (no lens model there)."""
    (tmp_path / "s.toml").write_text(SMALL_SCENARIO + FISHEYE)
    sc = load_scenario(tmp_path / "s.toml")
    cal = sim_calibration(sc.camera, 90.0)
    assert cal.fx_px == pytest.approx(320.0) and cal.distortion_model == "equidistant"
    fish = PassCamera(sc, 0).camera.render_pair(4.0, 0.3, 0.2)
    rect_l, rect_r = Rectifier(cal)(*fish)
    pin = StereoCamera(World(build_route(sc.segments), sc.world),
                       replace(sc.camera, model="pinhole", fx_px=cal.fx_px))
    window = cv2.createHanningWindow((64, 64), cv2.CV_32F)
    for rect, side in ((rect_l, "left"), (rect_r, "right")):
        ref = pin.render(4.0, 0.3, 0.2, side).astype(np.float32)
        shifts = []
        for y in range(200, 480 - 64, 64):  # the textured ground, across the whole width
            for x in range(0, 640 - 64, 64):
                (dx, dy), _ = cv2.phaseCorrelate(ref[y:y + 64, x:x + 64],
                                                 rect[y:y + 64, x:x + 64].astype(np.float32),
                                                 window)
                shifts.append(math.hypot(dx, dy))
        # rendered, then rectified: two bilinear resamplings move a patch by well under half
        # a pixel; reading the lens as plumb_bob misplaces the sides by tens of pixels
        assert max(shifts) < 0.5, (side, max(shifts))
    # the fisheye sees what the pinhole cannot: beyond 45 deg, inside the image circle
    assert fish[0][240, 10] > 0 and fish[0][5, 5] == 0  # a corner is outside the circle


def test_camera_model_keys_are_checked(tmp_path):
    for text, message in (('[camera]\nmodel = "fisheye"\n', "model is unknown"),
                          ('[camera]\ndistortion = [0, 0, 0, 0]\n', 'for model = "equidistant"'),
                          ('[camera]\nmodel = "equidistant"\ndistortion = [0, 0]\n',
                           r"must be \[k1, k2, k3, k4\]")):
        (tmp_path / "s.toml").write_text(SMALL_SCENARIO + text)
        with pytest.raises(ScenarioError, match=message):
            load_scenario(tmp_path / "s.toml")


@pytest.fixture(scope="module")
def fisheye_map(tmp_path_factory):
    d = tmp_path_factory.mktemp("fisheye")
    (d / "s.toml").write_text(SMALL_SCENARIO + FISHEYE)
    record(RecordConfig(d / "s.toml", d / "teach.mcap", rate_hz=5.0))
    res = teach(TeachConfig(map_dir=d / "map", log=d / "teach.mcap", stereo=STEREO))
    assert res.vo_failures == 0
    return d


def test_fisheye_log_is_read_as_fisheye(fisheye_map):
    log = Log(fisheye_map / "teach.mcap")
    cal = resolve_calibration(log, detect_stereo(log))
    # by default 90 deg (the lens sees 105 deg across); the map keeps the 80 deg it was taught at
    assert cal.needs_rectification and cal.left.fisheye and cal.rectified_fov_deg == 90.0
    assert cal.baseline_m == pytest.approx(0.24)
    c = load_map(fisheye_map / "map").info.camera["calibration"]
    assert c["distortion_model"] == "equidistant" and c["rectified_fov_deg"] == 80.0
    assert c["fx_px"] == pytest.approx(320 / math.tan(math.radians(40)))


def test_fisheye_teach_drift_and_relocalization_against_truth(fisheye_map):
    d = fisheye_map
    err, dist, yaw = _drift(d / "teach.mcap", d / "map")
    print(f"fisheye teach, 9 m at 5 Hz: drift {100 * err / dist:.2f} %, yaw {yaw:.2f} deg")
    assert dist == pytest.approx(9.0, abs=0.5)
    assert err < 0.01 * dist  # the pinhole pair's bar on this 9 m route (test_teach_log)
    assert abs(yaw) < 0.5
    r = repeat(RepeatConfig(map_dir=d / "map", scenario_path=d / "s.toml", trial=1))
    print(f"fisheye relocalization: median {1e3 * r.localization_error_p50_m:.2f} mm, "
          f"p99 {1e3 * r.localization_error_p99_m:.2f} mm")
    assert r.completed and r.interventions == 0 and r.localized_fraction >= 0.99
    # issue 13: <= 2 cm median lateral error of the vision estimate against the truth
    assert r.localization_error_p50_m <= 0.02
    assert r.localization_error_p99_m < 0.05  # the pinhole pair's bar (test_repeat_vision)


@pytest.mark.skipif(not FULL, reason="minutes of rendering: VTR_TEST_ALL=1 (make test-all)")
def test_fisheye_drift_on_experiment_one_at_ten_hertz(tmp_path):
    """Issue 13's bar, as the pinhole pair's: <= 0.5 % of distance over experiment 1's 40 m."""
    shutil.copy(EXP1, tmp_path / "exp1.toml")
    with open(tmp_path / "exp1.toml", "a") as f:
        f.write(FISHEYE)
    log = tmp_path / "exp1.mcap"
    record(RecordConfig(tmp_path / "exp1.toml", log))
    assert teach(TeachConfig(map_dir=tmp_path / "m", log=log, stereo=STEREO)).vo_failures == 0
    err, dist, yaw = _drift(log, tmp_path / "m")
    assert dist == pytest.approx(40.0, abs=1.0)
    assert err <= 0.005 * dist  # measured 0.30 % (at the default 90 deg, fx 320: 0.61 %)
    assert abs(yaw) <= 0.5
