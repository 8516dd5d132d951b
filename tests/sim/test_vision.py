"""Vision in the simulator's loop (``sim/vision.py``): the drive loop's prediction gates its
relocalizations as a log repeat's does (one ``control.deadreckon.PredictionGate``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vtr_cli.sim.drive import drive_repeat
from vtr_cli.sim.passcam import PassCamera
from vtr_cli.sim.scenario import load_scenario
from vtr_cli.sim.vision import VisionLocalizer, true_vertices
from vtr_cli.store.mapstore import load_map

WRONG_FROM_S, WRONG_TO_S = 4.0, 4.3  # three steps whose every keyframe match is wrong
WRONG_LEFT_M = 2.0  # by this much to the left: within reloc's 3 m of the vertex, far from 1 m


class _WrongMatches(VisionLocalizer):
    """Every keyframe match between WRONG_FROM_S and WRONG_TO_S puts the base WRONG_LEFT_M
    to the left of where the frame saw it (a view of a parallel lane taken for this one)."""

    def __call__(self, t_s, st, vertex, **gate):
        against = self.reloc.against
        if WRONG_FROM_S <= t_s < WRONG_TO_S:
            def wrong(*a, **kw):
                r = against(*a, **kw)
                if r is None:
                    return r
                shift = np.eye(4)
                shift[1, 3] = WRONG_LEFT_M
                return replace(r, T_vertex_base=r.T_vertex_base @ shift)
            self.reloc.against = wrong
        try:
            return super().__call__(t_s, st, vertex, **gate)
        finally:
            self.reloc.against = against


def test_a_simulated_repeat_refuses_a_fix_far_from_the_prediction(sim_teach):
    """The small scenario's trial 1 with vision, three steps of wrong keyframe matches 2 m to
    the left: the simulator's loop gave the Relocalizer no predicted pose, so they were fixes
    and the controller steered on a 2 m lateral error. Gated by the prediction (1 m plus half
    of 5 m/s^2 times 0.1 s squared), they are no fixes: the wheel odometry carries the pose
    (dead-reckoned), the estimate stays within issue 12's 3 cm relocalization median plus
    the odometry's 1.5 % of 0.15 m of the truth, and the trial completes."""
    sc = load_scenario(sim_teach / "s.toml")
    vmap = load_map(sim_teach / "map")
    loc = _WrongMatches(vmap, PassCamera(sc, 1))
    run = drive_repeat(sc, vmap.vertices, 1, sc.speed_for_trial(1), np.zeros(len(vmap.vertices)),
                       sc.controller, sc.ilc, localizer=loc,
                       true_vertices=true_vertices(sc, vmap))
    steps = run.steps
    wrong = steps[(steps["time_s"] >= WRONG_FROM_S - 1e-9) & (steps["time_s"] < WRONG_TO_S)]
    assert len(wrong) == 3 and set(wrong["status"]) == {"dead-reckoned"}
    off = (wrong["lateral_error_m"] - wrong["true_lateral_error_m"]).abs().max()
    assert off <= 0.03 + 0.015 * 0.15, off
    assert run.completed and run.interventions == 0
