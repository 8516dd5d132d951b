"""``vtr repeat LOG`` on a frozen camera: a pair whose images repeat the previous pair's, pixel
for pixel, under a new stamp. Those images are of the earlier time: a fix from them is a stale
pose at a new stamp (zero speed, then the motion of two frames over one dt)."""

from __future__ import annotations

import shutil

import pytest

from tests.helpers.logs import SIM_SPEED_NOISE_MPS, crafted_stereo_log, speed_error_mps
from tests.helpers.paths import SHARED
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import read_steps

FROZEN = range(30, 35)  # the camera frozen for 0.5 s (five pairs repeat the 29th's images)


def frozen(frames, at):
    """``frames`` with those at the indexes ``at`` carrying the images of the frame before."""
    out = list(frames)
    for k in sorted(at):
        out[k] = (out[k][0], *out[k - 1][1:])
    return out


def test_a_frozen_camera_is_no_fix_and_leaves_the_speed_true(sim_teach, tmp_path):
    """The small scenario's teach log (0.4 m/s) repeated on its own map, vision speed only,
    with the camera frozen for five frames: before, each frozen frame was a fix at the 29th
    frame's pose (the speed fell to 0.13 m/s, then 6 frames of motion over one dt gave
    0.59 m/s). Now frozen frames are lost (no odometry to carry them), the search is not
    widened, the next frame is localized, and every localized speed is the truth's within
    SIM_SPEED_NOISE_MPS."""
    log = crafted_stereo_log(sim_teach / "teach.mcap", tmp_path / "frozen.mcap",
                             lambda frames: frozen(frames[:60], FROZEN))
    m = shutil.copytree(sim_teach / "map", tmp_path / "map")
    r = repeat(RepeatConfig(map_dir=m, trial=1, log=log, odometry_topic=None, experiences=0))
    steps = read_steps(load_map(m), 1)
    assert r.frames_lost == len(FROZEN) and r.degraded
    assert list(steps["status"].iloc[list(FROZEN)]) == ["lost"] * len(FROZEN)
    assert steps["status"].iloc[max(FROZEN) + 1:].eq("localized").all()
    assert speed_error_mps(sim_teach / "teach.mcap", steps) <= SIM_SPEED_NOISE_MPS


def test_a_frozen_kitti_frame_spikes_no_speed_and_keeps_the_gate(kitti_even_map, tmp_path):
    """kitti-straight's odd frames on the even frames' map with frame 8 carrying frame 7's
    images: before, it was dead-reckoned by VO against frame 7 (no motion), frame 9 was lost
    and the speed after it 15.7 m/s (truth ~12). Now frame 8 alone is lost, frame 9 is gated
    by the prediction (the velocity before the freeze, over two frames' time) and localized,
    and the speed stays within SPEED_NOISE_MPS of the truth's fastest."""
    if not SHARED.exists():
        pytest.skip(f"{SHARED} is absent: the real recordings live in ../shared/data")
    from tests.helpers.kitti import SPEED_NOISE_MPS, crafted_odd_log, repeat_on, truth_speed_max

    log = crafted_odd_log(tmp_path, lambda frames: frozen(frames, [8]))
    r, steps = repeat_on(kitti_even_map, log)
    assert steps["status"].iloc[8] == "lost" and r.frames_lost == 1
    assert steps["status"].iloc[9:].eq("localized").all()
    fixed = steps[steps["status"] == "localized"]
    assert fixed["speed_mps"].max() <= truth_speed_max(steps) + SPEED_NOISE_MPS
