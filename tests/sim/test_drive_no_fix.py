"""A simulated repeat where no frame ever localizes: the robot waits where it was put, within
the dead-reckoning limits, then is lost."""

from __future__ import annotations

from tests.helpers.scenarios import SMALL_SCENARIO


def test_a_repeat_where_no_frame_localizes_stops_within_the_dead_reckoning_limits():
    """The start without a fix, when no frame ever localizes (a scene the keyframes do
    not know): the robot, which has no pose to carry (its start offset is unknown to it), waits
    where it was put for at most 2 s (the dead-reckoning time limit, ``control.deadreckon``),
    then is lost: stopped, counted as an intervention, the trial unfinished; no step claims a
    pose and the robot never moved."""
    import numpy as np

    from vtr_cli.sim.drive import drive_repeat, drive_teach
    from vtr_cli.sim.scenario import parse_scenario

    sc = parse_scenario(SMALL_SCENARIO)
    v = drive_teach(sc).vertices
    run = drive_repeat(sc, v, 1, 0.5, np.zeros(len(v)), sc.controller, sc.ilc,
                       localizer=lambda t_s, st, vertex, **gate: None, true_vertices=v)
    status = run.steps["status"].tolist()
    assert set(status) == {"lost"} and run.steps["lateral_error_m"].isna().all()
    assert not run.completed and run.interventions == 1
    dt = 1.0 / sc.robot.control_rate_hz
    assert run.steps["time_s"].iloc[-1] <= 2.0 + dt  # the dead-reckoning time limit, 2 s
    xy = run.steps[["true_x_m", "true_y_m"]].to_numpy()
    assert np.abs(xy - xy[0]).max() == 0.0
