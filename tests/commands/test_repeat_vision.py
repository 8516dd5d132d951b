"""vtr repeat --sim with vision in the loop: rendered pairs relocalized against a VO-taught map."""

import json
import shutil

import pytest

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import read_memory, read_steps


@pytest.fixture(scope="module")
def vision_map(sim_vision_trial, sim_teach, tmp_path_factory):
    """A copy of the shared VO-taught map with the shared vision trial 1, since these tests add
    trials to it: (folder, trial 1's RepeatResult)."""
    d = tmp_path_factory.mktemp("vision")
    shutil.copy(sim_teach / "s.toml", d / "s.toml")
    shutil.copytree(sim_vision_trial[1], d / "map")
    return d, sim_vision_trial[2]


def test_vision_closed_loop_matches_the_truth(vision_map):
    d, first = vision_map
    results = [first, repeat(RepeatConfig(map_dir=d / "map", scenario_path=d / "s.toml",
                                          trial=2))]
    for r in results:
        assert r.completed and r.interventions == 0 and not r.degraded
        assert r.localized_fraction >= 0.99
        assert r.localization_error_p50_m < 0.02 and r.localization_error_p99_m < 0.05
        assert r.localization_heading_error_p50_deg < 0.3
        assert r.localization_heading_error_p99_deg < 1.0
    vmap = load_map(d / "map")
    steps = read_steps(vmap, 2)
    assert set(steps["status"]) <= {"localized", "dead-reckoned"}
    assert abs(read_memory(vmap, 2).omega_ff_radps).max() > 0  # learning from vision errors
    summary = json.loads((d / "map" / "trials" / "0002" / "summary.json").read_text())
    assert summary["localization"] == "vision"


def test_vision_needs_a_map_of_this_scenario(vision_map, tmp_path):
    other = tmp_path / "other.toml"
    other.write_text(SMALL_SCENARIO.replace("seed = 7", "seed = 8"))
    one_line_error(vtr("repeat", "--sim", other, "--map", vision_map[0] / "map", "--trial", 1,
                       "--force", "--localization", "vision"), 1, "vtr sim record")
