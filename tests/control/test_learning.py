"""The pure trial-to-trial update: what a trial teaches and what it does not."""

import math

import numpy as np
import pandas as pd
import pytest

from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.control.feedforward import rescale_feedforward
from vtr_cli.control.learning import (
    RECOVERED_SPEED_FRACTION,
    recovering_steps,
    trial_errors,
    update,
)
from vtr_cli.control.lifted import PlantModel
from vtr_cli.model.memory import Memory
from vtr_cli.model.vertices import Vertices
from vtr_cli.params import ControllerParams, IlcParams
from vtr_cli.sim.drive import drive_repeat, drive_teach
from vtr_cli.sim.scenario import parse_scenario


def test_the_steps_after_an_intervention_until_back_at_speed_are_marked():
    speed = np.r_[np.full(5, 1.0), np.zeros(1), np.linspace(0.1, 1.0, 10), np.full(5, 1.0)]
    status = ["localized"] * len(speed)
    status[5] = "intervention"
    steps = pd.DataFrame({"status": status, "speed_mps": speed, "speed_cmd_mps": 1.0})
    mask = recovering_steps(steps)
    back = int(np.argmax(speed[6:] >= RECOVERED_SPEED_FRACTION)) + 6
    assert not mask[:5].any() and mask[5:back].all() and not mask[back:].any()
    # on sand the robot drives at 90 % of the command: back at 95 % of that
    slow = steps.assign(speed_mps=0.9 * speed)
    assert recovering_steps(slow).sum() == mask.sum()
    # a log's table (no commanded speed, no interventions) has none
    assert not recovering_steps(steps.drop(columns="speed_cmd_mps")).any()


def test_interventions_do_not_teach():
    """Issue 14: the steps after an operator puts the robot back at rest were learned as if
    they were the route. Driven off a tight corridor by a wrong feedforward, the vertices
    passed while it gets back to speed keep their feedforward, the others learn."""
    sc = parse_scenario(SMALL_SCENARIO.replace(
        "start_lateral_offset_m = 0.1", "start_lateral_offset_m = 0.1\ncorridor_m = 0.05"))
    v = drive_teach(sc).vertices
    ff = np.full(len(v), 0.3)
    run = drive_repeat(sc, v, 1, 0.5, ff, sc.controller, sc.ilc)
    assert run.interventions > 0
    errors = trial_errors(run.steps, len(v))
    assert errors.recovering.sum() >= 2
    nan = np.full(len(v), np.nan)
    previous = Memory("m", 0, ff, nan, nan, nan)
    r = sc.robot
    result = update(previous, 1, run.steps, v, sc.controller, sc.ilc,
                    PlantModel(r.control_rate_hz, r.delay_s, r.lag_s, r.yaw_gain, r.understeer),
                    learn=True, safe=False, history_m=[], speeds_mps=[0.5])
    kept = errors.recovering
    np.testing.assert_array_equal(result.memory.omega_ff_radps[kept], ff[kept])
    learned = np.isfinite(errors.lateral_error_m) & ~kept
    assert np.abs(result.memory.omega_ff_radps[learned] - ff[learned]).max() > math.radians(1)
    assert result.figures()["vertices_kept_after_interventions"] == kept.sum()


def test_an_unknown_speed_is_not_a_steady_one():
    """Issue 14 defect 6: ``max(speeds) <= 1.05 min(speeds)`` with a NaN speed depended on the
    order (max(nan, 1) is nan, max(1, nan) is 1): no freeze without known speeds."""
    sc = parse_scenario(SMALL_SCENARIO)
    v = drive_teach(sc).vertices
    run = drive_repeat(sc, v, 1, 0.5, np.zeros(len(v)), sc.controller, sc.ilc)
    n = len(v)
    nan = np.full(n, np.nan)
    # errors 0 and 0.011 m the two trials before: where this trial's exceed 0.021 m they grew
    # by more than freeze_growth_m (0.01 m) twice, and freeze at a steady speed
    grown = [np.full(n, 0.0), np.full(n, 0.011)]

    def frozen(speeds):
        return update(Memory("m", 0, np.zeros(n), nan, nan, nan), 3, run.steps, v,
                      sc.controller, sc.ilc, PlantModel(), learn=True, safe=False,
                      history_m=grown, speeds_mps=speeds).frozen

    assert frozen([0.5, 0.5, 0.5]).any()
    for speeds in ([math.nan, 0.5, 0.5], [0.5, math.nan, 0.5], [0.5, 0.5, math.nan]):
        assert not frozen(speeds).any()


def _intervention_table(n: int, at: int) -> pd.DataFrame:
    """Two control steps a vertex at 1.0 m/s, drifting left up to 0.4 m at vertex ``at``,
    where an operator puts the robot back at rest; it is back at speed ten steps on."""
    vertex, speed, status, lat = [], [], [], []
    for i in range(n):
        speeds = [1.0, 1.0]
        if i == at:
            speeds += list(np.linspace(0.0, 0.9, 10))
        for k, s in enumerate(speeds):
            vertex.append(i)
            speed.append(s)
            status.append("intervention" if i == at and k == 2 else "localized")
            lat.append(0.4 * min(i, at) / at if (i < at or k < 2) else 0.0)
    return pd.DataFrame({"vertex": vertex, "status": status, "speed_mps": speed,
                         "speed_cmd_mps": 1.0, "lateral_error_m": lat, "heading_error_rad": 0.0,
                         "ilc_lateral_error_m": lat, "ilc_heading_error_rad": 0.0})


def test_a_vertex_learns_at_the_speed_its_errors_were_measured_at():
    """Issue 14: the feedforward spiked to the 45 deg/s bound at the vertex of an
    intervention. Its errors come from the steps at 1.0 m/s before the operator stepped in,
    but its speed was the mean of all its steps, the ten from rest after included (0.54
    m/s here): the update was stored as learned at 0.2 m/s, and the next trial at 1.0 m/s
    applied it scaled up by the speed ratio and more (a yaw rate is a curvature times a
    speed; understeer). A vertex's speed is that of the steps it learns from."""
    n, at = 60, 40
    steps = _intervention_table(n, at)
    errors = trial_errors(steps, n)
    assert errors.lateral_error_m[at] == pytest.approx(0.4)
    assert errors.speed_mps[at] == pytest.approx(1.0)
    x = np.arange(n) * 0.2
    v = Vertices.planar(np.arange(n) * 200_000_000, x, x, np.zeros(n), np.zeros(n))
    nan = np.full(n, np.nan)
    plant = PlantModel(10.0, 0.15, 0.3, 0.75, 0.5)
    ilc = IlcParams(law="norm-optimal")
    result = update(Memory("m", 0, np.zeros(n), nan, nan, nan), 1, steps, v,
                    ControllerParams(), ilc, plant, learn=True, safe=False, history_m=[],
                    speeds_mps=[1.0])
    memory = result.memory
    applied = rescale_feedforward(memory.omega_ff_radps, memory.speed_mps, np.full(n, 1.0),
                                  np.zeros(n), plant.understeer)
    # what the next trial applies at 1.0 m/s is what was learned for 1.0 m/s
    np.testing.assert_allclose(applied, memory.omega_ff_radps, atol=1e-12)
    assert np.abs(applied).max() < math.radians(ilc.max_ff_dps)
