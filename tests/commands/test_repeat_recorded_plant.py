"""The robot a repeat log says it was recorded with (its MCAP ``vtr_sim`` metadata's ``robot``,
JSON) is read as a crafted file is: a value that is not a JSON document is a one-line error
naming the log and the fix, never a traceback (review 5: one nested past json's recursion limit
raised RecursionError). The log is written by the mcap reference writer."""

import pytest
from mcap.writer import Writer

from vtr_cli.commands.repeat import _recorded_plant
from vtr_cli.errors import VtrError


@pytest.mark.parametrize("robot", ["{not json", "[" * 100_000])
def test_a_recorded_robot_that_is_not_json_is_refused_naming_the_log(tmp_path, robot):
    log = tmp_path / "repeat.mcap"
    with open(log, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("vtr_sim", {"robot": robot})
        w.finish()
    with pytest.raises(VtrError, match="robot is not JSON.*--params") as e:
        _recorded_plant(log)
    assert str(e.value).startswith(str(log)) and "\n" not in str(e.value)
