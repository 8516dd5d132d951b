"""``vtr repeat LOG`` on crafted logs whose stamps go backwards or repeat: each such pair is
left out (counted in ``skipped_messages``: a degraded finish, exit 3), never a step back in
time in the step table nor a wrong speed."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from tests.conftest import crafted_stereo_log
from tests.test_cli import vtr
from tests.test_logrepeat_frozen import SIM_SPEED_NOISE_MPS, speed_error_mps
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
