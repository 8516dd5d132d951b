"""The memory estimate of a simulated run (issue 29): a scenario whose values are each within
their bounds but together ask for gigabytes is refused at load, naming the key; the project's
own scenarios fit."""

import pytest

from tests.helpers.paths import EXP1, EXP2
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.budget import TEXTURE_CELL_BYTES, WORK_BYTES, run_cost
from vtr_cli.errors import ScenarioError
from vtr_cli.sim.scenario import check_pass_budget, load_scenario, parse_scenario, texture_cells


@pytest.mark.parametrize("path", [EXP1, EXP2])
def test_the_sample_scenarios_fit_the_budget(path):
    sc = load_scenario(path)  # refused at load otherwise
    assert texture_cells(sc) * TEXTURE_CELL_BYTES < WORK_BYTES


@pytest.mark.parametrize("text,key", [
    # issue 29's measurements before: 4.0 GB, 5.0 GB, 1.5 GB, 3.4 GB; never finished
    (SMALL_SCENARIO + "[world]\nground_res_m = 0.005\n", "ground_res_m = 0.005"),
    (SMALL_SCENARIO.replace("[[3.0, 0.0], [3.0, 0.3], [3.0, 0.0]]", "[[2000.0, 0.0]]"),
     "ground_res_m = 0.02"),
    (SMALL_SCENARIO + "[world]\nground_range_m = 60\n", "ground_range_m = 60"),
    (SMALL_SCENARIO.replace("control_rate_hz = 10", "control_rate_hz = 1000")
     + "[teach]\nvertex_spacing_m = 1e-4\n", "[teach] vertex_spacing_m = 0.0001"),
    (SMALL_SCENARIO.replace("control_rate_hz = 10", "control_rate_hz = 1000").replace(
        "speed_mps = 0.5", "speed_mps = 0.01"), "control_rate_hz = 1000 at [repeat] speed_mps"),
])
def test_a_scenario_beyond_the_budget_is_refused_naming_the_key(text, key):
    with pytest.raises(ScenarioError, match="beyond vtr's memory budget") as e:
        parse_scenario(text, "s.toml")
    assert key in str(e.value) and str(e.value).startswith("s.toml: ")


def test_a_repeat_speed_given_as_an_option_is_checked_too():
    sc = parse_scenario(SMALL_SCENARIO, "s.toml")
    check_pass_budget(sc, 0.5, "--speed")
    with pytest.raises(ScenarioError, match="at --speed = 1e-09 m/s"):
        check_pass_budget(sc, 1e-9, "--speed")


def test_the_cost_grows_with_what_a_run_holds():
    base = run_cost(40.0, 0.2, 0.35, 10.0, 1000)
    assert run_cost(40.0, 0.2, 0.035, 10.0, 1000).steps == pytest.approx(10 * base.steps, 1e-2)
    assert run_cost(40.0, 0.02, 0.35, 10.0, 1000).band > 10 * base.band  # vertices x reach
    assert run_cost(40.0, 0.2, 0.35, 10.0, 4000).texture == 4 * base.texture
