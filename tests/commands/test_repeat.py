import logging

import numpy as np
import pytest

from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.errors import LockError, TrialError
from vtr_cli.sim.scenario import load_scenario
from vtr_cli.store.lock import map_lock
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import list_trials, read_memory, read_steps


def run(small_map, small_scenario, trial, **kw):
    return repeat(RepeatConfig(map_dir=small_map, scenario_path=small_scenario, trial=trial, **kw))


def test_trials_chain_through_the_memory(small_map, small_scenario):
    r1 = run(small_map, small_scenario, 1)
    assert r1.completed and not r1.degraded and r1.interventions == 0
    assert r1.max_lateral_error_m >= abs(r1.start_lateral_offset_m) - 0.02
    vmap = load_map(small_map)
    mem1 = read_memory(vmap, 1)
    assert np.any(mem1.omega_ff_radps != 0.0)
    run(small_map, small_scenario, 2)
    steps2 = read_steps(vmap, 2)
    # trial 2 applied trial 1's memory at each step's place on the path, at the speed driven
    # there: each vertex's at the vertex, linear towards the neighbour on the step's side
    v = steps2["vertex"].to_numpy()
    speed = steps2["speed_mps"].to_numpy()
    assert np.isfinite(mem1.speed_mps[v[speed > 0.2]]).all()
    lon = steps2["longitudinal_error_m"].to_numpy()
    n = len(vmap.vertices)
    j = np.clip(v + np.where(lon >= 0, 1, -1), 0, n - 1)
    d = vmap.vertices.distance_m
    w = np.where(j != v, np.minimum(np.abs(lon) / np.maximum(np.abs(d[j] - d[v]), 1e-12), 1), 0)
    # applied at another speed, a vertex's feedforward keeps the curvature the robot achieves
    # (command curvature kappa + omega / v over 1 + understeer v^2) that it was learned for
    u = load_scenario(small_scenario).robot.understeer
    kappa = vmap.vertices.curvature_per_m
    m = speed > 0.2
    v1 = speed[m]

    def at_this_speed(i):
        learned_for = (kappa[i] + mem1.omega_ff_radps[i] / mem1.speed_mps[i]) / (
            1 + u * mem1.speed_mps[i] ** 2)
        return v1 * (learned_for * (1 + u * v1 ** 2) - kappa[i])

    expected = (1 - w[m]) * at_this_speed(v[m]) + w[m] * at_this_speed(j[m])
    np.testing.assert_allclose(steps2["omega_ff_radps"].to_numpy()[m], expected, rtol=1e-9,
                               atol=1e-12)
    # at the speed both vertices learned at: the memory itself, interpolated
    same = (np.abs(speed - mem1.speed_mps[v]) < 1e-9) & (np.abs(speed - mem1.speed_mps[j]) < 1e-9)
    assert same.sum() > 50
    ff = mem1.omega_ff_radps
    np.testing.assert_allclose(steps2["omega_ff_radps"][same],
                               ((1 - w) * ff[v] + w * ff[j])[same])
    assert list_trials(vmap) == [1, 2]


def test_numbering_and_force(small_map, small_scenario, caplog):
    run(small_map, small_scenario, 1)
    run(small_map, small_scenario, 2)
    with pytest.raises(TrialError, match="needs trial 3"):
        run(small_map, small_scenario, 4)
    with pytest.raises(TrialError, match="exists"):
        run(small_map, small_scenario, 1)
    with caplog.at_level(logging.WARNING):
        r = run(small_map, small_scenario, 1, force=True)
    assert r.discarded_trials == [1, 2]
    assert "discarding trials 1-2" in caplog.text
    assert list_trials(load_map(small_map)) == [1]


def test_ilc_off_keeps_the_memory_and_applies_none(small_map, small_scenario):
    run(small_map, small_scenario, 1)
    r = run(small_map, small_scenario, 2, ilc=False, speed_mps=0.3)
    assert r.speed_mps == 0.3 and r.ilc is False
    vmap = load_map(small_map)
    np.testing.assert_array_equal(read_memory(vmap, 2).omega_ff_radps,
                                  read_memory(vmap, 1).omega_ff_radps)
    assert (read_steps(vmap, 2)["omega_ff_radps"] == 0.0).all()


def test_a_locked_map_is_refused(small_map, small_scenario):
    with map_lock(small_map), pytest.raises(LockError, match="in use"):
        run(small_map, small_scenario, 1)
    assert list_trials(load_map(small_map)) == []


def test_repeat_is_deterministic(small_map, small_scenario):
    a = run(small_map, small_scenario, 1)
    b = run(small_map, small_scenario, 1, force=True)
    assert a.max_lateral_error_m == b.max_lateral_error_m
    assert a.rms_heading_error_deg == b.rms_heading_error_deg


def test_speed_auto_steps_up_holds_and_steps_down():
    """--speed auto (the paper's experiment 2): up a step after a trial within the bound, held
    between the bound and half again, down a step after an intervention or beyond half again,
    never under the start speed nor over the maximum."""
    from vtr_cli.commands.repeat import SpeedAuto

    auto = SpeedAuto(step_mps=0.1, max_lateral_error_m=0.2, max_mps=1.0)
    ok = {"speed_mps": 0.6, "max_lateral_error_m": 0.15, "interventions": 0}
    assert auto.next_speed(None, 0.35) == 0.35
    assert auto.next_speed(ok, 0.35) == pytest.approx(0.7)
    assert auto.next_speed({**ok, "max_lateral_error_m": 0.25}, 0.35) == 0.6  # held
    assert auto.next_speed({**ok, "max_lateral_error_m": 0.31}, 0.35) == pytest.approx(0.5)
    assert auto.next_speed({**ok, "interventions": 1}, 0.35) == pytest.approx(0.5)
    assert auto.next_speed({**ok, "speed_mps": 0.4, "interventions": 2}, 0.35) == 0.35
    assert auto.next_speed({**ok, "speed_mps": 0.95}, 0.35) == 1.0


def test_speed_auto_slows_down_after_an_intervention(small_map, small_scenario):
    """The speed-down branch end to end: trial 1 at 0.4 m/s within the bound, trial 2 a step
    faster in a corridor of 2 cm (under the 0.05-0.1 m start offset: it intervenes), trial 3
    a step slower again."""
    from vtr_cli.commands.repeat import SpeedAuto

    auto = SpeedAuto(start_mps=0.4, step_mps=0.1)
    r1 = run(small_map, small_scenario, 1, speed_auto=auto)
    assert r1.speed_mps == 0.4 and r1.interventions == 0
    small_scenario.write_text(small_scenario.read_text().replace(
        "start_lateral_offset_m = 0.1", "start_lateral_offset_m = 0.1\ncorridor_m = 0.02"))
    r2 = run(small_map, small_scenario, 2, speed_auto=auto)
    assert r2.speed_mps == pytest.approx(0.5) and r2.interventions > 0
    r3 = run(small_map, small_scenario, 3, speed_auto=auto)
    assert r3.speed_mps == pytest.approx(0.4)


def test_the_result_returned_is_the_summary_read_back(small_map, small_scenario):
    """One summary type written, read and returned: every field of the result but what only the
    run knows is a field of the summary model, with the value the trial store reads back,
    including which trial the feedforward was learned from."""
    import dataclasses
    import math

    from vtr_cli.commands.repeat import RUN_FIELDS, RepeatResult
    from vtr_cli.store.trials import (
        SUMMARY_FIELDS,
        SUMMARY_FIGURES,
        SUMMARY_OPTIONAL,
        read_summary,
    )

    repeat(RepeatConfig(map_dir=small_map, scenario_path=small_scenario, trial=1))
    result = repeat(RepeatConfig(map_dir=small_map, scenario_path=small_scenario, trial=2))
    stored = read_summary(load_map(small_map), 2)
    fields = {f.name: f for f in dataclasses.fields(RepeatResult)}
    summary_model = {**SUMMARY_FIELDS, **SUMMARY_OPTIONAL, **SUMMARY_FIGURES}
    assert set(fields) - set(RUN_FIELDS) <= set(summary_model)
    for name in set(fields) - set(RUN_FIELDS):
        got = getattr(result, name)
        want = stored.get(name, fields[name].default if fields[name].default_factory is
                          dataclasses.MISSING else fields[name].default_factory())
        same = (isinstance(got, float) and isinstance(want, float) and math.isnan(got)
                and math.isnan(want)) or got == want
        assert same, (name, got, want)
    assert result.learned_from == stored["learned_from"] and result.learned_from["trial"] == 1
