"""Corrupt messages: skipped and counted (the run finishes degraded), or with --strict an error."""

import json

import pytest

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.logs import corrupt_log
from vtr_cli.errors import LogError
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import StereoOptions, StereoStream, choose_stereo


def pairs(path, strict):
    log = Log(path, strict=strict)
    topics, cal = choose_stereo(log, StereoOptions(strict=strict))
    stream = StereoStream(log, topics, cal)
    return sum(1 for _ in stream), log.skipped


def test_corrupt_messages_are_skipped_and_counted(tmp_path):
    n, skipped = pairs(corrupt_log(tmp_path / "c.mcap"), strict=False)
    assert skipped == 2 and n == 4  # two pairs lost their left or right image


def test_strict_stops_at_the_first(tmp_path):
    with pytest.raises(LogError, match=r"c\.mcap: .* corrupt .* without --strict"):
        pairs(corrupt_log(tmp_path / "c.mcap"), strict=True)


def test_through_the_command(tmp_path):
    log = corrupt_log(tmp_path / "c.mcap")
    p = vtr("info", log, "--json")
    assert p.returncode == 3, p.stderr  # read around them: degraded
    assert json.loads(p.stdout)["stereo"]["skipped_messages"] == 2
    one_line_error(vtr("info", log, "--strict"), 1, "c.mcap", "--strict")
