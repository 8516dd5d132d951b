"""``vtr repeat LOG`` after a loss: the search's first fix is not gated by the prediction (the
robot is lost: there is none), and the gate must then wait for two fixes as at the log's
start. It did not (``PredictionGate`` kept its count of fixes), so the first fix after the
loss armed the gate with the motion from the estimate before the loss to that fix: a wrong
search fix (a view of a parallel lane) then refused every true fix until dead reckoning from
it ended (2 s). Also: one prediction a frame (the log path predicted the motion twice).
Hygiene 6 (review 5, by reading; stop 23's left-alone list)."""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest

from tests.helpers.golden import assert_golden
from tests.helpers.logs import crafted_stereo_log
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.control import deadreckon
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import STEPS_FILE, read_steps, trial_dir
from vtr_cli.vision.reloc import Relocalizer

FRAMES = 30  # of the small scenario's teach log (0.4 m/s, 10 Hz): ~1 m of its first straight
BLANK = range(12, 15)  # nothing to see (uniform grey): no fix, no VO, no odometry: lost
WRONG = 15  # the search's fix: every keyframe match of this frame is WRONG_LEFT_M to the left
WRONG_LEFT_M = 2.0  # within reloc's 3 m of a vertex (a fix), twice the gate's 1 m
# the teach log repeated on its own map: a true estimate is within the relocalization's
# error of the taught path (issue 12's 3 cm); the wrong fix is WRONG_LEFT_M off it
TRUE_M = 0.03


def blanked(frames):
    """The first FRAMES pairs, those of BLANK uniform (each its own grey: no frozen frame)."""
    out = list(frames[:FRAMES])
    for k in BLANK:
        stamp, left, right = out[k]
        out[k] = (stamp, np.full_like(left, 60 + k), np.full_like(right, 60 + k))
    return out


class _WrongSearch(Relocalizer):
    """Frame WRONG's keyframe matches put the base WRONG_LEFT_M to the left of where the frame
    saw it; every other frame's are true (the frame told by the calls of ``corrected``, one a
    frame)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.frame = -1

    def corrected(self, pts):
        self.frame += 1
        return super().corrected(pts)

    def against(self, *a, **kw):
        r = super().against(*a, **kw)
        if r is None or self.frame != WRONG:
            return r
        shift = np.eye(4)
        shift[1, 3] = WRONG_LEFT_M
        return replace(r, T_vertex_base=r.T_vertex_base @ shift)


@pytest.fixture(scope="module")
def after_a_loss(sim_teach, tmp_path_factory):
    """The crafted log repeated (vision speed, no odometry): its steps, and how many times the
    motion was predicted."""
    d = tmp_path_factory.mktemp("loss")
    log = crafted_stereo_log(sim_teach / "teach.mcap", d / "loss.mcap", blanked)
    m = shutil.copytree(sim_teach / "map", d / "map")
    calls = []
    predict = deadreckon.MotionEstimate.predict

    def counted(self, t_s):
        calls.append(t_s)
        return predict(self, t_s)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("vtr_cli.loop.logsource.Relocalizer", _WrongSearch)
        mp.setattr(deadreckon.MotionEstimate, "predict", counted)
        repeat(RepeatConfig(map_dir=m, trial=1, log=log, odometry_topic=None, experiences=0))
    # the losses' step table, frozen before the one step loop (issue 26)
    assert_golden("loss.csv", trial_dir(load_map(m), 1) / STEPS_FILE)
    return read_steps(load_map(m), 1), calls


def test_true_fixes_after_a_wrong_search_fix_are_taken(after_a_loss):
    """Before: the frames after the wrong fix were refused and dead-reckoned from it, 2 m off,
    for 2 s (20 frames). Now the gate waits for two fixes after the loss, as at the log's
    start: the next frame's true fix is taken, and from it on every estimate is within TRUE_M
    of the taught path (the one frame that the velocity from the wrong fix to the true one
    refuses is dead-reckoned by VO from the true fix)."""
    steps, _ = after_a_loss
    status = steps["status"].tolist()
    assert status[BLANK.start:BLANK.stop] == ["lost"] * len(BLANK)
    assert status[WRONG] == "localized"
    assert abs(steps["lateral_error_m"].iloc[WRONG]) > WRONG_LEFT_M - TRUE_M  # it was wrong
    assert status[WRONG + 1] == "localized"
    after = steps.iloc[WRONG + 1:]
    assert after["status"].isin(["localized", "dead-reckoned"]).all()
    assert after["lateral_error_m"].abs().max() <= TRUE_M
    assert (after["status"] == "localized").sum() >= len(after) - 1


def test_the_motion_is_predicted_once_a_frame(after_a_loss):
    """The log path predicted the motion for the nearest vertex, then again inside the gate's
    prior (the same numbers: step tables byte-identical before and after)."""
    steps, calls = after_a_loss
    assert len(calls) == len(steps) == FRAMES
