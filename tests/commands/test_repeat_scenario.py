"""`repeat --sim` refuses a scenario other than the one the map was taught with (issue 28)."""

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import list_trials


def test_repeat_with_another_scenario_is_refused_and_stores_nothing(tmp_path, small_map,
                                                                      small_scenario):
    other = tmp_path / "other.toml"
    other.write_text(SMALL_SCENARIO.replace('name = "small"', 'name = "other"')
                     .replace("[3.0, 0.3]", "[3.0, -0.3]"))
    p = vtr("repeat", "--map", small_map, "--sim", other, "--trial", 1)
    # bad input is a one-line error (exit 1, errors.py) naming both scenarios and the fix
    one_line_error(p, 1, str(other), "'other'", "'small'", str(small_scenario.resolve()),
                   f"--sim {small_scenario.resolve()}")
    assert list_trials(load_map(small_map)) == []  # nothing stored in the map's history


def test_repeat_with_the_taught_scenario_is_not_refused(small_map, small_scenario):
    p = vtr("repeat", "--map", small_map, "--sim", small_scenario, "--trial", 1)
    assert p.returncode == 0, p.stderr
    assert list_trials(load_map(small_map)) == [1]


def test_the_map_s_scenario_edited_since_the_teach_runs_with_a_warning(small_map,
                                                                       small_scenario):
    """A trial setting changed in the map's own scenario (the corridor) is no other route."""
    small_scenario.write_text(small_scenario.read_text().replace(
        "start_lateral_offset_m = 0.1", "start_lateral_offset_m = 0.1\ncorridor_m = 0.3"))
    p = vtr("repeat", "--map", small_map, "--sim", small_scenario, "--trial", 1)
    assert p.returncode == 0, p.stderr
    assert "edited since the teach" in p.stderr
    assert list_trials(load_map(small_map)) == [1]
