"""``vtr repeat LOG`` on kitti-straight's odd frames against the map of its even frames
(../shared/data), crafted: a log starting between searched vertices, blanked frames, a
relocalization the robot cannot have reached."""

from __future__ import annotations

import shutil

import numpy as np

from tests.helpers.kitti import (
    SPEED_NOISE_MPS,
    crafted_odd_log,
    kitti_base,
    repeat_on,
    truth_speed_max,
)
from vtr_cli.commands.convert import ConvertConfig, convert


def test_a_kitti_log_starting_between_searched_vertices_is_found_at_once(kitti_even_map,
                                                                        tmp_path):
    """The search for a first fix tried every 3rd vertex, and a pose is accepted only within
    MAX_OFFSET_M (3 m) of the vertex it matched: on KITTI's map (vertices 2.4 m apart) the
    tried vertices are 7.2 m apart, and a log starting at frame 21 (1.2 m past vertex 10,
    3.6 m from the tried 9 and 12) was lost for its first 2 frames (and a frozen frame, a
    camera repeating its last image, was followed by 2 lost frames, now 1). The stride keeps
    three vertex gaps within the 3 m: here every vertex is tried."""
    from tests.helpers.paths import shared
    from vtr_cli.commands.repeat import RepeatConfig, repeat
    from vtr_cli.store.mapstore import load_map
    from vtr_cli.store.trials import read_steps

    log = tmp_path / "late.mcap"
    convert(ConvertConfig("kitti", shared("kitti-straight"), log, first=21, every=2))
    m = shutil.copytree(kitti_even_map, tmp_path / "map")  # the shared map stays unchanged
    r = repeat(RepeatConfig(map_dir=m, trial=1, log=log))
    steps = read_steps(load_map(m), 1)
    assert steps["status"].iloc[0] == "localized" and r.frames_lost == 0


def test_four_blanked_kitti_frames_leave_speed_and_errors_true(kitti_even_map, tmp_path):
    """Issue 12 defect 1, end to end: the odd frames repeated with 4 of them blanked (black
    images: nothing to match). The first fix after them divided 5 frames of motion by one
    frame's dt (30.6 m/s, the truth ~12) and the next relocalization was 0.51 m off. Now the
    blanked frames are lost (nothing else to carry the pose by), the frame after them is
    localized, the vision speed stays within SPEED_NOISE_MPS of the truth's fastest, and the
    lateral errors agree with poses.txt within issue 12's 3 cm median."""
    from vtr_cli.store.mapstore import load_map

    blanked = {8, 9, 10, 11}
    log = crafted_odd_log(tmp_path, lambda frames: [
        (t, left * 0, right * 0) if k in blanked else (t, left, right)
        for k, (t, left, right) in enumerate(frames)])
    r, steps = repeat_on(kitti_even_map, log)
    assert r.frames_lost == len(blanked)
    assert list(steps["status"].iloc[sorted(blanked)]) == ["lost"] * len(blanked)
    assert steps["status"].iloc[max(blanked) + 1] == "localized"
    vertices = load_map(kitti_even_map).vertices
    fixed = steps[steps["status"] == "localized"]
    d_lat = [row.lateral_error_m - (np.linalg.inv(kitti_base(vertices.stamp_ns[row.vertex]))
                                    @ kitti_base(row.stamp_ns))[1, 3]
             for row in fixed.itertuples()]
    assert np.median(np.abs(d_lat)) <= 0.03
    assert fixed["speed_mps"].max() <= truth_speed_max(steps) + SPEED_NOISE_MPS


def test_a_relocalization_the_robot_cannot_have_reached_is_no_fix(kitti_even_map, tmp_path):
    """Issue 12 defect 2: relocalization was never checked against the predicted pose in
    ``vtr repeat LOG`` (Relocalizer took a prior, no caller gave one). Frame 8 of the odd
    frames carries frame 9's images (a frame out of order, or a view that looks like one
    further on): it matched a vertex within the 3 m gate and was taken as a fix 2.4 m ahead
    of where the robot could be, the speed jumping to 16.6 m/s. Gated by the prediction (the
    velocity between the last two fixes), it is no fix, and the speed stays true."""
    log = crafted_odd_log(tmp_path, lambda frames: [
        (t, *frames[k + 1][1:]) if k == 8 else (t, left, right)
        for k, (t, left, right) in enumerate(frames)])
    r, steps = repeat_on(kitti_even_map, log)
    assert steps["status"].iloc[8] != "localized"
    assert steps["status"].iloc[10:].eq("localized").all()  # found again at once
    fixed = steps[steps["status"] == "localized"]
    assert fixed["speed_mps"].max() <= truth_speed_max(steps) + SPEED_NOISE_MPS
