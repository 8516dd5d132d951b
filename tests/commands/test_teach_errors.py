"""Teach refuses what the map reader would refuse, before it writes a map, and an error in its
last check is one line."""

from __future__ import annotations

import pytest

from tests.helpers.scenarios import FAST_SCENARIO
from vtr_cli.errors import LogError
from vtr_cli.model.vertices import MAX_FRAME_TRAVEL_M


def test_teach_refuses_a_frame_gap_the_map_reader_would_refuse(tmp_path):
    """A log whose frames lie 40 m apart (a camera gap, or a rate too low for the speed) was
    taught into a map that load_map then refused as damaged ("re-create the map", which gives
    the same map), and ``vtr teach`` ended in a traceback (its degraded check reads the map
    outside the error handler). Teach refuses it, naming the log, and leaves no map."""
    from vtr_cli.commands.record import RecordConfig, record
    from vtr_cli.commands.teach import TeachConfig, teach

    (tmp_path / "s.toml").write_text(FAST_SCENARIO)
    log = tmp_path / "fast.mcap"
    record(RecordConfig(tmp_path / "s.toml", log, rate_hz=0.1))
    assert 4.0 / 0.1 > 0.2 + MAX_FRAME_TRAVEL_M  # the premise: one frame's travel is too far
    with pytest.raises(LogError, match=r"fast\.mcap: the frame at .* m from the last vertex"):
        teach(TeachConfig(map_dir=tmp_path / "m", log=log, odometry_topic="/odom"))
    assert not (tmp_path / "m").exists()

def test_an_error_in_teachs_degraded_check_is_one_line(small_scenario, tmp_path, monkeypatch):
    """``vtr teach`` read the finished map back for its degraded causes outside the CLI's error
    handler: a map that read back refused (the 40 m frame gap above, or a map changed by
    another process in between) ended in a traceback. A VtrError there is one line, exit 1."""
    from click.testing import CliRunner

    import vtr_cli.degraded
    from vtr_cli.cli import main
    from vtr_cli.errors import MapFormatError

    def refused(result):
        raise MapFormatError(f"{result.map_dir}/vertices.csv: damaged; re-create the map")

    monkeypatch.setattr(vtr_cli.degraded, "teach_causes", refused)
    r = CliRunner().invoke(main, ["teach", "--sim", str(small_scenario),
                                  "--map", str(tmp_path / "m")])
    assert isinstance(r.exception, SystemExit) and r.exit_code == 1  # not the MapFormatError
    assert "vtr: error: " in r.output and "re-create the map" in r.output
