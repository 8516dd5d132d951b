import re

import pytest

from tests.conftest import EXP1, EXP2, SMALL_SCENARIO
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
