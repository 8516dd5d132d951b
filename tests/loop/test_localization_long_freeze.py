"""A camera frozen for longer than dead reckoning may carry a pose (``MAX_DEAD_RECKON_S``)
measures nothing for that long: the robot is lost, searched for around where it was last
estimated, not tried at where the velocity before the freeze would have taken it."""

from __future__ import annotations

from tests.loop.test_localization_states import DT_S, Scripted, drive, machine, route
from vtr_cli.control.deadreckon import MAX_DEAD_RECKON_S
from vtr_cli.loop.states import FROZEN, LOCALIZED, LOST, NOTHING

FREEZE_S = 60.0  # a minute frozen: 30 m at the route's 0.5 m/s, were the robot driving on


def test_a_robot_parked_through_a_long_freeze_is_found_where_it_stood():
    loc, _ = machine()
    src = Scripted()
    frames = route(10)
    parked = frames[-1]["pose"]
    n = int(FREEZE_S / DT_S)
    frames += [{"pose": parked, "stale": True, "motion": False}] * n
    frames += [{"pose": parked}] * 3
    ests = drive(loc, frames, src)
    frozen = ests[10:10 + n]
    # the frozen frames within the limit after the last fix keep the state (the one at the
    # limit itself is float rounding away)
    within = int(MAX_DEAD_RECKON_S / DT_S) - 1
    assert all(e.event == FROZEN and e.state == LOCALIZED for e in frozen[:within])
    assert frozen[-1].state == LOST and NOTHING in {e.event for e in frozen}
    assert ests[10 + n].status == LOCALIZED  # the first real frame: where it stood
