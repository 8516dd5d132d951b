import math

import numpy as np
import pytest

from tests.conftest import SMALL_SCENARIO
from vtr_cli.geometry import wrap_angles
from vtr_cli.sim.drive import drive_repeat, drive_teach, start_offset
from vtr_cli.sim.scenario import parse_scenario


def test_teach_cuts_vertices_by_distance_or_rotation():
    sc = parse_scenario(SMALL_SCENARIO.replace("[3.0, 0.3]", "[3.0, 0.6]"))
    v = drive_teach(sc).vertices
    ds = np.diff(v.distance_m)
    dyaw = np.abs(wrap_angles(np.diff(v.yaw_rad)))
    assert v.distance_m[-1] == pytest.approx(9.0, abs=0.3)
    # every vertex was cut by one rule or the other, by the first control step past it
    step = sc.teach_speed_mps / sc.robot.control_rate_hz
    assert np.all((ds[:-1] >= 0.2 - 1e-9) | (dyaw[:-1] >= math.radians(3.5) - 1e-9))
    assert np.all(ds < 0.2 + step + 1e-6)
    assert np.any(ds < 0.15)  # in the bend (6.9 deg per 0.2 m) the rotation rule cuts first


def test_repeat_is_reproducible_and_starts_offset():
    sc = parse_scenario(SMALL_SCENARIO)
    v = drive_teach(sc).vertices
    ff = np.zeros(len(v))
    a = drive_repeat(sc, v, 2, 0.5, ff, sc.controller, sc.ilc)
    b = drive_repeat(sc, v, 2, 0.5, ff, sc.controller, sc.ilc)
    assert a.steps.equals(b.steps)
    assert a.completed and a.interventions == 0
    off = start_offset(sc, 2)
    assert 0.05 <= abs(off) <= 0.1
    assert a.steps["true_lateral_error_m"].iloc[0] == pytest.approx(off, abs=1e-9)
    assert start_offset(sc, 3) != off


def test_leaving_the_corridor_is_an_intervention():
    sc = parse_scenario(SMALL_SCENARIO.replace("start_lateral_offset_m = 0.1",
                                               "start_lateral_offset_m = 0.1\ncorridor_m = 0.05"))
    v = drive_teach(sc).vertices
    # a large wrong feedforward drives the robot off the path
    run = drive_repeat(sc, v, 1, 0.5, np.full(len(v), 0.3), sc.controller, sc.ilc)
    assert run.interventions > 0
    assert (run.steps["status"] == "intervention").sum() == run.interventions
    assert run.steps["true_lateral_error_m"].abs().max() < 0.05 + 0.5 * 0.1 + 0.05
