"""A repeat on a log is checked against vtr's memory budget before its first frame (issue 29),
by the estimate simulated passes use: the steps, the vertices and the lifted band at the
robot's rate, and the map's blocks it keeps."""

from __future__ import annotations

import pytest

from vtr_cli import budget
from vtr_cli.errors import LogError
from vtr_cli.logs.reader import open_log
from vtr_cli.loop import logsource
from vtr_cli.store.mapstore import load_map


@pytest.fixture
def taught(sim_teach):
    return load_map(sim_teach / "map"), open_log(sim_teach / "teach.mcap")


def test_a_repeat_within_the_budget_passes(taught):
    vmap, log = taught
    logsource.check_log_budget(vmap, log, 200, 10.0, 0, 4)


def test_a_control_rate_beyond_what_the_budget_leaves_is_refused_naming_the_option(
        taught, monkeypatch):
    """At 1000 Hz the check's time series of the responses (60 s of steps for each of the
    map's 42 vertices, 16 B a step) take 40 MB; with a budget of 10 MB for the run's work
    the repeat is refused before any frame, naming --params' key."""
    vmap, log = taught
    monkeypatch.setattr(budget, "WORK_BYTES", 10 * 2**20)
    logsource.check_log_budget(vmap, log, 200, 10.0, 0, 4)  # 10 Hz: 0.4 MB
    with pytest.raises(LogError, match=r"^--params \[plant\] control_rate_hz of 1000 Hz over "
                                       r"the map's \d+ vertices .* beyond vtr's memory budget"):
        logsource.check_log_budget(vmap, log, 200, 1000.0, 0, 4)


def test_the_frames_of_a_long_log_are_counted(taught, monkeypatch):
    vmap, log = taught
    monkeypatch.setattr(budget, "WORK_BYTES", 10 * 2**20)
    frames = 10 * 2**20 // budget.STEP_BYTES + 1  # their rows alone pass the 10 MB left
    with pytest.raises(LogError, match=rf"teach\.mcap: its {frames} stereo frames"):
        logsource.check_log_budget(vmap, log, frames, 10.0, 0, 4)
