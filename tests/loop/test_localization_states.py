"""The localization state machine (``vtr_cli.loop.states``) on synthetic observation streams:
a straight route of vertices every 0.2 m (the teach rule), a robot driving it at 0.5 m/s with
frames at 10 Hz, and a source that relocalizes, measures motion, or does not, as each test
scripts it. No images, no map: milliseconds a test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vtr_cli.control.deadreckon import MAX_DEAD_RECKON_S
from vtr_cli.geometry import T_planar, relative_planar
from vtr_cli.loop import states
from vtr_cli.loop.states import (
    CARRIED,
    DEAD_RECKONED,
    FIX,
    FROZEN,
    LOCALIZED,
    LOST,
    NOTHING,
    PLACED,
    SEARCHING,
    STATES,
    TRANSITIONS,
    WAIT_OVER,
    WAITING,
    Localization,
)

SPACING_M = 0.2  # the teach rule's vertex spacing
N_VERTICES = 500  # 100 m of route
# 10 m of route, the robot in its middle (vertices 20-30): every window of the sweep (30
# either side of any centre) holds it, so a loss is recovered at the first frame that sees
SHORT = 50
MIDDLE_M = 4.0
SPEED_MPS = 0.5
DT_S = 0.1  # 10 Hz frames
NEIGHBOURS = 2  # the relocalizer's default window either side of the tried vertex


class _Fix:
    def __init__(self, vertex: int, pose):
        self.vertex, self.inliers = vertex, 50
        self.T_vertex_base = T_planar(relative_planar(_vertex_pose(vertex), pose))


def _vertex_pose(v: int):
    return (SPACING_M * v, 0.0, 0.0)


class Scripted:
    """A frame source over a script of frames: each frame is a dict with the true pose
    (``pose``), whether it can relocalize (``fix``, default True), a wrong offset of its fix
    (``wrong_m``: the fix put that far to the left), whether motion since the fix is measured
    (``motion``, default True: VO or odometry) and what was asked of it (``calls``)."""

    def __init__(self):
        self.fix_pose = None
        self.calls: list[tuple] = []

    def localize(self, frame, vertex, neighbours=None, stride=1, prior=None,
                 prior_jump_m=states.MAX_PRIOR_JUMP_M):
        self.calls.append((vertex, neighbours, prior is not None))
        if not frame.get("fix", True):
            return None
        x, y, yaw = frame["pose"]
        seen = (x, y + frame.get("wrong_m", 0.0), yaw)
        nearest = round(seen[0] / SPACING_M)
        window = NEIGHBOURS if neighbours is None else neighbours
        if abs(nearest - vertex) > window:
            return None
        r = _Fix(nearest, seen)
        if prior is not None:  # the relocalizer's gate: no pose farther than the jump
            if math.hypot(*(r.T_vertex_base[:2, 3] - prior[:2, 3])) > prior_jump_m:
                return None
        return r

    def fixed(self, frame, fix):
        self.fix_pose = frame["pose"]

    def motion_since_fix(self, frame, stale):
        if not frame.get("motion", True):
            return None, 0
        return relative_planar(self.fix_pose, frame["pose"]), 0


def machine(start=SEARCHING, vertex=0, predict_vertex=True, n_vertices=N_VERTICES):
    relocated: list[int] = []
    loc = Localization(n_vertices, lambda v: T_planar(_vertex_pose(v)),
                       lambda x, y: int(np.clip(round(x / SPACING_M), 0, n_vertices - 1)),
                       relocated.append, start=start, vertex=vertex,
                       predict_vertex=predict_vertex, window=30, stride=1)
    return loc, relocated


def drive(loc, frames, src=None, start_s=0.0):
    """Step ``loc`` through ``frames`` (dicts; ``stale`` marks a frozen frame); the estimates.
    The caller's part of the loop: the estimate's vertex is the one nearest its pose."""
    src = src or Scripted()
    out = []
    for k, f in enumerate(frames):
        est = loc.step(start_s + k * DT_S, f, src, stale=f.get("stale", False))
        if est.pose is not None:
            loc.vertex = int(round(est.pose[0] / SPACING_M))
        out.append(est)
    return out


def route(n, x0_m=1.0, **flags):
    """``n`` frames driving the route at SPEED_MPS from ``x0_m``, each with ``flags``."""
    return [{"pose": (x0_m + SPEED_MPS * DT_S * k, 0.0, 0.0), **flags} for k in range(n)]


def test_the_table_names_every_state_and_placing_always_waits():
    assert {s for s, _ in TRANSITIONS} == set(STATES)
    assert set(TRANSITIONS.values()) <= set(STATES)
    assert all(TRANSITIONS[(s, PLACED)] == WAITING for s in STATES)
    # a pose is carried only from a fix: no state without one has a CARRIED transition
    assert {s for s, e in TRANSITIONS if e == CARRIED} == {LOCALIZED, DEAD_RECKONED}
    with pytest.raises(ValueError):
        Localization(3, None, None, None, start=LOCALIZED)


def test_a_loss_is_dead_reckoned_for_two_seconds_then_searched_and_recovered():
    """The view goes blank (no fix) for 3 s with the motion measured: dead-reckoned while the
    fix is at most MAX_DEAD_RECKON_S old (control.deadreckon's limit; 1.5 m at 0.5 m/s would
    pass its 1 m first, so slow the robot to 0.3 m/s: 0.6 m in 2 s), then lost; when the view
    comes back the sweep finds it and tracking goes on, the tracker relocated to the fix."""
    loc, relocated = machine(n_vertices=SHORT)
    slow = [{"pose": (MIDDLE_M + 0.3 * DT_S * k, 0.0, 0.0)} for k in range(60)]
    for k in range(10, 40):
        slow[k]["fix"] = False
    ests = drive(loc, slow)
    status = [e.status for e in ests]
    assert status[:10] == [LOCALIZED] * 10
    # the last fix at frame 9: frames 10-28 are 0.1-1.9 s after it, 30-39 2.1-3.0 s (frame
    # 29, exactly at the limit, either)
    assert status[10:29] == [DEAD_RECKONED] * 19
    assert status[30:40] == [LOST] * 10
    assert ests[39].state == LOST
    assert status[40:] == [LOCALIZED] * 20
    assert relocated == [20, round(slow[40]["pose"][0] / SPACING_M)]  # the first fix, then
    for e, f in zip(ests[40:], slow[40:], strict=True):
        assert e.pose[0] == pytest.approx(f["pose"][0], abs=1e-9)


def test_a_loss_without_motion_is_lost_at_once():
    """No fix and nothing measuring the motion (no VO, no odometry): lost at the first such
    frame, pose-less, and the gate forgets its fixes (two needed again)."""
    loc, _ = machine(n_vertices=SHORT)
    frames = route(20, MIDDLE_M)
    for k in range(8, 12):
        frames[k] |= {"fix": False, "motion": False}
    ests = drive(loc, frames)
    assert [e.state for e in ests[8:12]] == [LOST] * 4
    assert all(e.pose is None for e in ests[8:12])
    assert ests[12].state == LOCALIZED
    assert loc.gate.fixes_in_a_row == 8  # counted again from the fix after the loss (12-19)


def test_a_wrong_fix_after_a_loss_does_not_refuse_the_true_ones():
    """The search after a loss finds a wrong fix (2 m to the left: within the relocalizer's 3
    m of a vertex, twice the gate's 1 m); the next frame's true fix must be taken. Armed by
    the velocity from before the loss to the wrong fix, the gate refused every true fix until
    dead reckoning from the wrong one ended (issue 23's test_logrepeat_loss, now without a
    log): the gate waits for two fixes after a loss, as at the start."""
    loc, _ = machine(n_vertices=SHORT)
    frames = route(40, MIDDLE_M)
    for k in range(12, 15):
        frames[k] |= {"fix": False, "motion": False}
    frames[15]["wrong_m"] = 2.0
    ests = drive(loc, frames)
    assert ests[15].state == LOCALIZED and ests[15].pose[1] == pytest.approx(2.0)
    assert ests[16].status == LOCALIZED and ests[16].pose[1] == pytest.approx(0.0, abs=1e-9)
    # from the true fixes on, every estimate is true (the one the velocity from the wrong fix
    # to the true one refuses is carried by the motion from the true fix)
    assert all(abs(e.pose[1]) < 1e-9 for e in ests[16:])
    assert sum(e.status == LOCALIZED for e in ests[16:]) >= len(ests[16:]) - 1


def test_the_prediction_gate_refuses_a_jump_while_tracking():
    """Tracking, a frame whose fix is 2 m off (a view that only looks like one further on) is
    no fix: it is dead-reckoned, and the estimate stays true."""
    loc, _ = machine()
    frames = route(20)
    frames[10]["wrong_m"] = 2.0
    ests = drive(loc, frames)
    assert ests[10].status == DEAD_RECKONED and abs(ests[10].pose[1]) < 1e-9
    assert ests[11].status == LOCALIZED


def test_a_frozen_camera_claims_no_pose_and_keeps_the_state():
    """Five frozen frames while tracking: no fix, no VO (the view of an earlier time). Without
    odometry each is pose-less but the state is kept (no search: the next frame is predicted
    and gated from the last estimate over the time since it); with odometry they are
    dead-reckoned."""
    for odometry in (False, True):
        loc, relocated = machine()
        src = Scripted()
        frames = route(20)
        for k in range(8, 13):
            frames[k] |= {"stale": True, "motion": odometry}
        ests = drive(loc, frames, src)
        frozen = ests[8:13]
        if odometry:
            assert [e.status for e in frozen] == [DEAD_RECKONED] * 5
        else:
            assert [e.status for e in frozen] == [LOST] * 5
            assert [e.state for e in frozen] == [LOCALIZED] * 5
            assert [e.event for e in frozen] == [FROZEN] * 5
        assert len(src.calls) == 2 + 7 + 7  # none while frozen (2: the search, its refine)
        vertex, neighbours, gated = src.calls[9]  # the frame after: tracked, gated
        assert neighbours is None and gated
        assert ests[13].status == LOCALIZED and relocated == [5]  # never searched again


def test_never_a_first_fix_waiting_ends_lost_after_the_limit():
    """Put down at a vertex (the simulator's start), nothing relocalizes: the robot waits for
    MAX_DEAD_RECKON_S (tried at its vertex each frame), then it is lost."""
    loc, _ = machine(start=WAITING, vertex=5, predict_vertex=False)
    frames = [{"pose": (1.0, 0.0, 0.0), "fix": False} for _ in range(30)]
    src = Scripted()
    ests = drive(loc, frames, src)
    waited = [k for k in range(30) if k * DT_S <= MAX_DEAD_RECKON_S + 1e-9]
    assert [e.state for e in ests[:len(waited)]] == [WAITING] * len(waited)
    assert ests[len(waited)].event == WAIT_OVER and ests[len(waited)].state == LOST
    assert all(e.pose is None for e in ests)
    assert {c[0] for c in src.calls[:len(waited)]} == {5}


def test_never_a_first_fix_the_search_sweeps_alternate_sides():
    """A log that never relocalizes: it stays searching, one window of 2 x 30 + 1 vertices a
    frame, around the start first, then further out on alternate sides (the whole route in
    the end), all pose-less."""
    loc, _ = machine()
    src = Scripted()
    ests = drive(loc, [{"pose": (1.0, 0.0, 0.0), "fix": False}] * 9, src)
    assert all(e.state == SEARCHING and e.event == NOTHING for e in ests)
    centres = [c[0] for c in src.calls]
    assert centres == [0, 61, -61 % N_VERTICES, 122, -122 % N_VERTICES, 183, -183 % N_VERTICES,
                       244, -244 % N_VERTICES]
    assert loc.sweep == 9


def test_a_log_starting_mid_route_is_found_by_the_sweep_and_tracked():
    """The robot is 30 m along (vertex 150): the sweep's fourth window (centre 122, vertices
    92-152) finds it; the tracker is relocated there and the sweep starts over."""
    loc, relocated = machine()
    ests = drive(loc, route(10, x0_m=30.0))
    assert [e.state for e in ests[:3]] == [SEARCHING] * 3
    assert ests[3].event == FIX and relocated == [151]  # frame 3 is at 30.15 m
    assert all(e.state == LOCALIZED for e in ests[3:]) and loc.sweep == 0


def test_an_intervention_waits_again_with_no_motion_to_predict_from():
    """Put down by hand while tracking: no fix to carry, no velocity (the prior is None until
    two fixes again), tried at the vertex it was put at."""
    loc, _ = machine(start=WAITING, predict_vertex=False)
    drive(loc, route(10, x0_m=0.0))
    loc.place(1.0, 40)
    assert loc.state == WAITING and loc.gate.motion.pose is None and loc.reckoner.pose is None
    src = Scripted()
    est = loc.step(1.0, {"pose": (8.0, 0.0, 0.0)}, src)
    assert est.state == LOCALIZED and src.calls == [(40, None, False)]


# A camera frozen for longer than dead reckoning may carry a pose (``MAX_DEAD_RECKON_S``)
# measures nothing for that long: the robot is lost, searched for around where it was last
# estimated, not tried at where the velocity before the freeze would have taken it.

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


def _completed(frames, route_m, plant_end=None):
    """Whether the trial of ``frames`` on the straight route (vertices at ``route_m``, their
    distance along it) completed: each estimate's distance along the route is its x."""
    from vtr_cli.loop.core import completed

    loc, _ = machine(n_vertices=SHORT)
    ests = drive(loc, frames)
    along = [e.pose[0] if e.pose is not None else math.nan for e in ests]
    return completed([e.status for e in ests], along, route_m, plant_end)


END_M = SPACING_M * (SHORT - 1)  # the route's last vertex
ROUTE_M = SPACING_M * np.arange(SHORT)
STEP_M = SPEED_MPS * DT_S  # 5 cm a frame


def test_frames_lost_at_the_end_after_a_pose_in_reach_of_it_complete_the_route():
    """The robot was localized within the route's last vertex gap, then its last frames were
    lost: it was there (a log plays on to its end), and the trial is completed."""
    frames = route(round((END_M - 8.0) / STEP_M) + 1, 8.0)  # 8 m to the last vertex
    for f in frames[-3:]:
        f |= {"fix": False, "motion": False}
    assert _completed(frames, ROUTE_M)


def test_a_loss_that_began_short_of_the_end_leaves_the_route_unfinished():
    """Lost from 0.4 m before the last vertex (twice the last gap): nothing measured that the
    robot got to the end, so it did not; nor did a trial that never localized."""
    frames = route(round((END_M - 8.0) / STEP_M) + 1, 8.0)
    for f in frames[-9:]:
        f |= {"fix": False, "motion": False}
    assert not _completed(frames, ROUTE_M)
    assert not _completed([f | {"fix": False, "motion": False} for f in frames], ROUTE_M)


def test_a_last_vertex_just_past_the_one_before_is_reached_within_a_step():
    """The teach log's last frame (the last vertex) came 1 cm after a vertex: frames 5 cm
    apart jump that last gap, and the last one, 4 cm before the end, is within a step of it."""
    route_m = np.append(ROUTE_M, END_M + 0.01)
    frames = [f for f in route(60, 7.02) if f["pose"][0] <= END_M + 0.01 - 0.03]
    assert END_M + 0.01 - frames[-1]["pose"][0] == pytest.approx(0.04)
    assert _completed(frames, route_m)


def test_the_simulator_decides_by_its_robot_passing_the_last_vertex():
    """Where the plant knows (the simulated robot), its end decides: stopped short (lost,
    out of time) is not completed even with a pose in reach of the end."""
    frames = route(round((END_M - 8.0) / STEP_M) + 1, 8.0)
    assert _completed(frames, ROUTE_M, plant_end=True)
    assert not _completed(frames, ROUTE_M, plant_end=False)
    assert not _completed([f | {"fix": False, "motion": False} for f in frames], ROUTE_M,
                          plant_end=True)
