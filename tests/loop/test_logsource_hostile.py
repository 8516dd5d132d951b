"""``vtr repeat LOG`` on crafted logs whose stamps go backwards or repeat: each such pair is
left out (counted in ``skipped_messages``: a degraded finish, exit 3), never a step back in
time in the step table nor a wrong speed."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from tests.helpers.cli import vtr
from tests.helpers.logs import SIM_SPEED_NOISE_MPS, crafted_stereo_log, speed_error_mps
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import read_steps

FRAMES = 40
BAD = 20  # the crafted pair


@pytest.mark.parametrize("craft", [
    pytest.param(lambda before: before[-2] - 100_000_000, id="backwards"),
    pytest.param(lambda before: before[-1], id="a-repeated-stamp"),
])
def test_a_pair_out_of_stamp_order_is_left_out(sim_teach, tmp_path, craft):
    """Before, the pair was a step back in time (or of no time) in the step table, and the
    repeat finished ok (exit 0)."""
    def crafted(frames):
        frames = frames[:FRAMES]
        frames[BAD] = (craft([f[0] for f in frames[:BAD]]), *frames[BAD][1:])
        return frames

    log = crafted_stereo_log(sim_teach / "teach.mcap", tmp_path / "c.mcap", crafted)
    m = shutil.copytree(sim_teach / "map", tmp_path / "map")
    p = vtr("repeat", log, "--map", m, "--trial", 1, "--experiences", 0, "--json")
    assert p.returncode == 3 and "Traceback" not in p.stderr, p.stderr
    assert "is not after the one before" in p.stderr
    out = json.loads(p.stdout)
    assert out["skipped_messages"] == 1
    steps = read_steps(load_map(m), 1)
    assert len(steps) == FRAMES - 1 and (np.diff(steps["stamp_ns"]) > 0).all()
    assert (np.diff(steps["step"]) == 1).all()
    assert speed_error_mps(sim_teach / "teach.mcap", steps) <= SIM_SPEED_NOISE_MPS


def fx_grows_at_the_bad_pair(k, side, fields):
    """The left CameraInfo's K and P with fx 10 % larger from pair BAD on."""
    if k >= BAD and side == "left":
        fields["k"] = [fields["k"][0] * 1.1, *fields["k"][1:]]
        fields["p"] = [fields["p"][0] * 1.1, *fields["p"][1:]]
    return fields


def test_a_camera_info_that_changes_mid_log_is_refused(sim_teach, tmp_path):
    """The pair is rectified and relocalized with the first CameraInfo throughout: a log whose
    left camera's K and P change (fx 10 % larger) at pair 20 repeated to the end with the old
    calibration (exit 0). Now it is one line naming the log, the topic and where (exit 1)."""
    log = crafted_stereo_log(sim_teach / "teach.mcap", tmp_path / "c.mcap",
                             lambda frames: frames[:FRAMES], fx_grows_at_the_bad_pair)
    m = shutil.copytree(sim_teach / "map", tmp_path / "map")
    p = vtr("repeat", log, "--map", m, "--trial", 1, "--experiences", 0)
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("vtr: error: ")]
    assert p.returncode == 1 and len(errors) == 1 and "Traceback" not in p.stderr, p.stderr
    assert str(log) in errors[0] and "/stereo/left/camera_info changes at" in errors[0]
    assert not (m / "trials" / "0001").exists()


def test_teach_refuses_a_camera_info_that_changes_mid_log(sim_teach, tmp_path):
    """Teach rectifies and triangulates the whole log with its first CameraInfo, as repeat
    does: a left K and P whose fx grows 10 % at pair 20 gave a map of two scales (exit 0).
    Now it is one line naming the log and the topic (exit 1), and no map is left."""
    log = crafted_stereo_log(sim_teach / "teach.mcap", tmp_path / "c.mcap",
                             lambda frames: frames[:FRAMES], fx_grows_at_the_bad_pair)
    p = vtr("teach", log, "--map", tmp_path / "m")
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("vtr: error: ")]
    assert p.returncode == 1 and len(errors) == 1 and "Traceback" not in p.stderr, p.stderr
    assert str(log) in errors[0] and "/stereo/left/camera_info changes at" in errors[0]
    assert not (tmp_path / "m").exists()
