"""The localization of a repeat, one explicit state machine for recorded logs and the
simulator (paper section III: relocalize each frame against the nearest keyframe, dead-reckon
between fixes, search when lost).

States:

- ``waiting``: put down at a known vertex (the simulator's start, an intervention) with no fix
  since: the robot stands there and each frame is relocalized against that vertex and its
  neighbours, for at most ``MAX_DEAD_RECKON_S``; then it is lost.
- ``searching``: where the robot is is unknown (a log starts anywhere on the route): windows of
  ``2 * window + 1`` vertices are searched, around the last vertex first, then further out on
  alternate sides, one window a frame (the sweep), until a frame relocalizes.
- ``localized``: the frame relocalized; the next is tried against the vertex nearest the
  predicted pose, gated by the prediction (``PredictionGate``).
- ``dead-reckoned``: no fix, the pose carried from the last fix by the motion measured since
  (visual odometry against the fixed frame, wheel odometry), within ``control.deadreckon``'s
  limits.
- ``lost``: no fix and nothing carries the pose: the errors are NaN (never learned from), the
  gate forgets the motion's link to the estimate before, and the sweep searches (a simulated
  robot is stopped there: its plant ends the trial).

A frozen frame (the images of the frame before, under a new stamp) is no measurement: no fix,
no visual odometry; only the wheel odometry can carry it, and where nothing does, it leaves the
state as it was (the next frame is predicted and gated from the last estimate over the time
since it), while tracking for at most ``MAX_DEAD_RECKON_S`` after the last fix: beyond it
nothing measured where the robot went, and it is lost (the sweep searches around the vertex
it was last tried at).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vtr_cli.control.deadreckon import MAX_DEAD_RECKON_S, DeadReckoner, PredictionGate
from vtr_cli.geometry import Pose2, planar
from vtr_cli.model.localization import MAX_PRIOR_JUMP_M
from vtr_cli.vision.reloc import MAX_OFFSET_M

WAITING, SEARCHING, LOCALIZED, DEAD_RECKONED, LOST = (
    "waiting", "searching", "localized", "dead-reckoned", "lost")
STATES = (WAITING, SEARCHING, LOCALIZED, DEAD_RECKONED, LOST)

# what a step observed: a relocalization; no fix but the motion since the last one carries the
# pose; neither; a frozen frame that nothing carries; waiting longer than MAX_DEAD_RECKON_S;
# the robot put down by hand at a vertex
FIX, CARRIED, NOTHING, FROZEN, WAIT_OVER, PLACED = (
    "fix", "carried", "nothing", "frozen", "wait-over", "placed")

# (state, event) -> the next state; a pair not in the table cannot happen (a robot with no fix
# since it was put down has nothing to carry, nor has a search)
TRANSITIONS: dict[tuple[str, str], str] = {
    (WAITING, FIX): LOCALIZED,
    (WAITING, NOTHING): WAITING,
    (WAITING, FROZEN): WAITING,
    (WAITING, WAIT_OVER): LOST,
    (SEARCHING, FIX): LOCALIZED,
    (SEARCHING, NOTHING): SEARCHING,
    (SEARCHING, FROZEN): SEARCHING,
    (LOCALIZED, FIX): LOCALIZED,
    (LOCALIZED, CARRIED): DEAD_RECKONED,
    (LOCALIZED, NOTHING): LOST,
    (LOCALIZED, FROZEN): LOCALIZED,
    (DEAD_RECKONED, FIX): LOCALIZED,
    (DEAD_RECKONED, CARRIED): DEAD_RECKONED,
    (DEAD_RECKONED, NOTHING): LOST,
    (DEAD_RECKONED, FROZEN): DEAD_RECKONED,
    (LOST, FIX): LOCALIZED,
    (LOST, NOTHING): LOST,
    (LOST, FROZEN): LOST,
    **{(s, PLACED): WAITING for s in STATES},
}
TRACKING = (LOCALIZED, DEAD_RECKONED)  # a pose to predict from and to carry on
SWEEPING = (SEARCHING, LOST)  # where the robot is is unknown: the sweep searches for it

START_SEARCH = 30  # vertices either side of a search window's centre


def search_stride(distance_m: np.ndarray) -> int:
    """Every how many vertices the search for a fix tries: 3 (a third of the cost) where three
    of the map's widest vertex gaps are within the relocalization's MAX_OFFSET_M, so that a
    frame anywhere between two tried vertices lies within half that gate of one; fewer on a
    map of sparse vertices (KITTI's at 10 Hz: 1.2 m, taught on every other frame: 2.4 m)."""
    gaps = np.diff(distance_m)
    widest = float(gaps.max()) if gaps.size else 0.0
    return 3 if widest <= 0 else max(1, min(3, int(MAX_OFFSET_M // widest)))


class Fix(Protocol):
    """A relocalization: the base's pose relative to ``vertex`` and its support."""

    vertex: int
    T_vertex_base: np.ndarray
    inliers: int


class Observer(Protocol):
    """What a frame source measures of one step's frame (``frame``: the source's own)."""

    def localize(self, frame, vertex: int, neighbours: int | None = None, stride: int = 1,
                 prior: np.ndarray | None = None,
                 prior_jump_m: float = MAX_PRIOR_JUMP_M) -> Fix | None:
        """The frame relocalized against ``vertex`` and its neighbours (None: no fix)."""

    def fixed(self, frame, fix: Fix) -> None:
        """The frame is the fix now: the one the motion since is measured from."""

    def motion_since_fix(self, frame, stale: bool) -> tuple[Pose2 | None, int]:
        """The motion (dx, dy, dyaw in the fix's frame) since the last fix and its VO inliers
        (0: not by VO), or None when nothing measured it (``stale``: a frozen frame, no VO)."""


@dataclass(frozen=True)
class Estimate:
    """One step's localization: the row's ``status`` (localized, dead-reckoned, lost), the
    map pose (None: no pose claimed), the support, and the fix when there was one."""

    status: str
    state: str
    event: str
    pose: Pose2 | None = None
    inliers: int = 0
    fix: Fix | None = None
    dt_s: float = 0.0  # since the estimate before (over frames without one; 0 at the first)
    velocity: Pose2 = (0.0, 0.0, 0.0)  # of the estimate in the map since the one before


class Localization:
    """The state machine (``TRANSITIONS``) over the steps of one repeat, with what it keeps:
    the prediction gate, the last fix (``DeadReckoner``), the sweep and the vertex the next
    frame is tried at (``vertex``: the caller sets the estimate's nearest after each pose).

    ``T_map_vertex(v)`` gives a vertex's map pose, ``nearest(x_m, y_m)`` the vertex nearest a
    map point (the path tracker's, advancing it), ``relocate(v)`` puts that tracker at a search's
    fix. ``predict_vertex``: a frame is tried at the vertex nearest the predicted pose (a log's
    frames may be a second apart), else at the last estimate's (the simulator's 0.1 s control
    step). ``window``, ``stride``: the sweep's half window and step (vertices)."""

    def __init__(self, n_vertices: int, T_map_vertex: Callable[[int], np.ndarray],
                 nearest: Callable[[float, float], int], relocate: Callable[[int], None],
                 start: str = SEARCHING, vertex: int = 0, predict_vertex: bool = True,
                 window: int = START_SEARCH, stride: int = 1):
        if start not in (WAITING, SEARCHING):
            raise ValueError(f"a repeat starts waiting or searching, not {start!r}")
        self.n_vertices, self.T_map_vertex = n_vertices, T_map_vertex
        self.nearest, self.relocate = nearest, relocate
        self.predict_vertex, self.window, self.stride = predict_vertex, window, stride
        self.state, self.vertex = start, vertex
        self.gate = PredictionGate()  # the last estimate, its velocity, the pose a fix must meet
        self.reckoner = DeadReckoner()  # the last fix
        self.sweep = 0  # windows searched since the last fix
        self.placed_s = 0.0  # when the robot was last put down

    def _go(self, event: str) -> str:
        self.state = TRANSITIONS[(self.state, event)]
        return self.state

    def place(self, t_s: float, vertex: int) -> None:
        """The robot was put down by hand at ``vertex`` at ``t_s``: nothing measured links it
        to any estimate before (no fix to carry, no motion to predict from)."""
        self._go(PLACED)
        self.vertex, self.placed_s = vertex, t_s
        self.reckoner.lose()
        self.gate = PredictionGate()

    def step(self, t_s: float, frame, source: Observer, stale: bool = False) -> Estimate:
        """Localize the step's ``frame`` at ``t_s`` (s, increasing) through ``source``;
        ``stale``: a frozen frame. Returns the estimate and moves the state on."""
        state = self.state
        predicted = self.gate.motion.predict(t_s)  # once a step
        prior, jump_m = None, MAX_PRIOR_JUMP_M
        if state not in SWEEPING:
            if state in TRACKING and predicted is not None and self.predict_vertex:
                self.vertex = self.nearest(predicted[0], predicted[1])
            prior, jump_m = self.gate.prior(t_s, self.T_map_vertex(self.vertex), predicted)
        if stale:  # the view of an earlier time: no fix, and no VO, at this stamp
            r = None
        elif state in SWEEPING:
            # around the last vertex first, then windows further out on alternate sides, one
            # per frame, so that a log starting anywhere on the route is found in the end
            step = (self.sweep + 1) // 2 * (1 if self.sweep % 2 else -1) * (2 * self.window + 1)
            r = source.localize(frame, (self.vertex + step) % self.n_vertices, self.window,
                                stride=self.stride)
            self.sweep = 0 if r is not None else self.sweep + 1
            if r is not None:  # refined against the found vertex and its neighbours
                r = source.localize(frame, r.vertex) or r
        else:  # gated by the prediction: a pose the robot cannot have reached is no fix
            r = source.localize(frame, self.vertex, prior=prior, prior_jump_m=jump_m)
        pose, inliers = None, 0
        if r is not None:
            pose, inliers, event = planar(self.T_map_vertex(r.vertex) @ r.T_vertex_base), \
                r.inliers, FIX
            if state in SWEEPING:
                self.relocate(r.vertex)
            self.reckoner.fixed(t_s, pose)
            source.fixed(frame, r)
        else:
            if state in TRACKING and not self.reckoner.expired(t_s):
                motion, inliers = source.motion_since_fix(frame, stale)
                pose = self.reckoner.carry(t_s, motion)
            if pose is not None:
                event = CARRIED
            elif stale and not (state in TRACKING and self.reckoner.expired(t_s)):
                event = FROZEN  # past the limit it measured nothing for too long: lost
            elif state == WAITING and t_s - self.placed_s > MAX_DEAD_RECKON_S:
                event = WAIT_OVER
            else:
                event = NOTHING
        new = self._go(event)
        if pose is None:
            if new == LOST:  # nothing links the estimate before the loss to the next one
                self.reckoner.lose()
                self.gate.lose()
            return Estimate(LOST, new, event, inliers=0)
        # since the last estimate, over *its* time (frames lost in between: not one dt)
        dt = t_s - self.gate.motion.t_s if self.gate.motion.t_s is not None else 0.0
        velocity = self.gate.update(t_s, pose, event == FIX)
        return Estimate(new, new, event, pose, inliers, r, dt, velocity)
