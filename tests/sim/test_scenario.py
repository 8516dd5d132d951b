import re

import pytest

from tests.helpers.paths import EXP1, EXP2
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.errors import ScenarioError
from vtr_cli.sim.scenario import load_scenario, parse_scenario


def test_sample_scenarios_parse():
    e1 = load_scenario(EXP1)
    assert e1.length_m == pytest.approx(40.0)
    assert {z.kind for z in e1.zones} == {"side-slope", "sand"}
    assert e1.ilc.gamma_u == 1.0
    e2 = load_scenario(EXP2)
    assert e2.length_m == pytest.approx(50.0)
    assert len(e2.speeds_mps) == 10
    assert e2.speed_for_trial(1) == 0.35 and e2.speed_for_trial(10) == 1.0
    assert e2.speed_for_trial(12) == 1.0  # past the list: the last speed
    assert e2.controller == e1.controller and e2.ilc == e1.ilc  # same gains, as in the paper


def bad(text: str, *fragments: str) -> None:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text, "my.toml")
    msg = str(err.value)
    assert msg.startswith("my.toml: ") and "\n" not in msg
    for f in fragments:
        assert f in msg, msg


def test_missing_key_names_file_and_key():
    bad(SMALL_SCENARIO.replace("lag_s = 0.3\n", ""), "[robot] lag_s", "missing")
    bad(SMALL_SCENARIO.replace('name = "small"\n', ""), "name", "missing")
    bad(re.sub(r"\[localization\]\n", "[localisation]\n", SMALL_SCENARIO), "[localization]")


def test_wrong_types_and_impossible_values():
    bad(SMALL_SCENARIO.replace("lag_s = 0.3", 'lag_s = "slow"'), "lag_s", "number")
    bad(SMALL_SCENARIO.replace("control_rate_hz = 10", "control_rate_hz = 0"), "control_rate_hz",
        "> 0")
    bad(SMALL_SCENARIO.replace("lag_s = 0.3", "lag_s = nan"), "lag_s", "finite")
    bad(SMALL_SCENARIO.replace("[3.0, 0.0], [3.0, 0.3]", "[-3.0, 0.0], [3.0, 0.3]"),
        "segments[0]", "length")
    bad(SMALL_SCENARIO.replace("seed = 7", "seed = 1.5"), "seed", "integer")
    bad(SMALL_SCENARIO.replace("speed_mps = 0.5", "speeds = []"), "speeds")
    bad(SMALL_SCENARIO.replace("to_m = 6.0", "to_m = 2.0"), "zones[0].to_m")


def test_unknown_zone_kind_and_bad_toml():
    bad(SMALL_SCENARIO.replace('kind = "side-slope"', 'kind = "ice"'), "zones[0].kind", "ice",
        "side-slope")
    bad("name = [", "not valid TOML")


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")


def test_unknown_keys_and_sections_are_refused_with_the_nearest_known_one():
    """Issue 14 defect 7: a typo must not run the experiment as if the key were absent."""
    bad(SMALL_SCENARIO.replace("start_lateral_offset_m = 0.1",
                               "start_lateral_offset_m = 0.1\ncorridor = 0.3"),
        "[repeat] corridor is not a known key", "corridor_m")
    bad(SMALL_SCENARIO + "[robot2]\nlag_s = 0.1\n", "section [robot2]", "robot")
    bad(SMALL_SCENARIO.replace("slope_deg = 12.0", "slope_deg = 12.0\nslope_dg = 3.0"),
        "zones[0].slope_dg", "slope_deg")
    bad(SMALL_SCENARIO + "[ilc]\nlookahed = 4\n", "[ilc] lookahed", "lookahead")


def test_a_required_key_spelled_in_other_case_is_named_as_typed():
    """[Robot] for [robot] (or Speed_mps for speed_mps) was 'table [robot] is missing: add
    it', telling the user to add what they wrote: the key as typed is named, with the one
    it should be."""
    bad(SMALL_SCENARIO.replace("[robot]", "[Robot]"), "section [Robot] is not a known key",
        "did you mean robot?")
    bad(SMALL_SCENARIO.replace("speed_mps = 0.5", "Speed_mps = 0.5"),
        "[repeat] Speed_mps is not a known key", "did you mean speed_mps?")


def test_unbounded_sizes_are_refused_at_parse_time():
    """A route of 1e9 m was accepted and ran without end (issue 14 defect 7)."""
    bad(SMALL_SCENARIO.replace("[3.0, 0.0]]", "[1e9, 0.0]]"), "segments", "20000 m",
        "in parts")
    bad(SMALL_SCENARIO.replace("start_lateral_offset_m = 0.1",
                               "start_lateral_offset_m = 0.1\ncorridor_m = 1e6"), "corridor_m",
        "<= 5")
    bad(SMALL_SCENARIO + "[ilc]\nlookahead = 100000\n", "lookahead", "<= 100")


def test_params_files_are_validated_like_scenarios(tmp_path):
    from vtr_cli.sim.scenario import load_tuning

    p = tmp_path / "p.toml"
    p.write_text("[plant]\ndelay_s = 0.1\nlag = 0.3\n")
    with pytest.raises(ScenarioError, match=r"\[plant\] lag is not a known key.*lag_s"):
        load_tuning(p)
    p.write_text("[plant]\nmax_yaw_rate_dps = 90\n[ilc]\nlaw = 'norm-optimal'\n")
    _, ilc, plant = load_tuning(p)
    assert plant["max_yaw_rate_dps"] == 90.0 and ilc.law == "norm-optimal"
    # a scenario file is validated whole, and its [robot] is the plant
    p.write_text(SMALL_SCENARIO.replace("seed = 7", "seed = 7\nsede = 3"))
    with pytest.raises(ScenarioError, match="sede"):
        load_tuning(p)
    p.write_text(SMALL_SCENARIO)
    assert load_tuning(p)[2]["max_yaw_rate_dps"] == 60.0


def test_a_number_past_any_quantity_is_refused_as_in_a_document():
    """Every number vtr reads is checked by one model (vtr_cli.validation): a scenario's too is
    bounded by MAX_NUMBER, what no quantity in its unit comes near (1e300 m of wall height was
    accepted, and its squares overflow)."""
    from vtr_cli.validation import MAX_NUMBER

    bad(SMALL_SCENARIO + "[world]\nwall_height_m = 1e300\n", "[world] wall_height_m",
        f"<= {MAX_NUMBER:g}")
    bad(SMALL_SCENARIO.replace("seed = 7", "seed = true"), "seed", "integer")
