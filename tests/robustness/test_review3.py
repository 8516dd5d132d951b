"""Review 3 (hostile review of the session's new code): repros of the defects found in it, each
written before its fix, and the edge cases it was tried on that hold."""

from __future__ import annotations

import pytest

from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.errors import LogError
from vtr_cli.store.mapstore import MAX_FRAME_TRAVEL_M

# a straight 90 m taught at 4 m/s and recorded at 0.1 Hz: frames 40 m apart, more than one
# frame's travel that load_map accepts between two vertices (MAX_FRAME_TRAVEL_M, 30 m)
FAST_SCENARIO = SMALL_SCENARIO.replace(
    "segments = [[3.0, 0.0], [3.0, 0.3], [3.0, 0.0]]\nteach_speed_mps = 0.4",
    "segments = [[90.0, 0.0]]\nteach_speed_mps = 4.0")


def test_teach_refuses_a_frame_gap_the_map_reader_would_refuse(tmp_path):
    """A log whose frames lie 40 m apart (a camera gap, or a rate too low for the speed) was
    taught into a map that load_map then refused as damaged ("re-create the map", which gives
    the same map), and ``vtr teach`` ended in a traceback (its degraded check reads the map
    outside the error handler). Teach refuses it, naming the log, and leaves no map."""
    from vtr_cli.record import RecordConfig, record
    from vtr_cli.teach import TeachConfig, teach

    (tmp_path / "s.toml").write_text(FAST_SCENARIO)
    log = tmp_path / "fast.mcap"
    record(RecordConfig(tmp_path / "s.toml", log, rate_hz=0.1))
    assert 4.0 / 0.1 > 0.2 + MAX_FRAME_TRAVEL_M  # the premise: one frame's travel is too far
    with pytest.raises(LogError, match=r"fast\.mcap: the frame at .* m from the last vertex"):
        teach(TeachConfig(map_dir=tmp_path / "m", log=log, odometry_topic="/odom"))
    assert not (tmp_path / "m").exists()


def test_vision_repeat_on_a_map_without_keyframes_is_a_localization_error(small_scenario,
                                                                          tmp_path):
    """``vtr repeat --sim S --map M --localization vision`` on a map taught in the simulator
    (no keyframes) ended in an AttributeError traceback: the keypoint-placement check read
    ``keyframes.get`` before VisionLocalizer's own refusal, which names the map."""
    from vtr_cli.errors import LocalizationError
    from vtr_cli.repeat import RepeatConfig, repeat
    from vtr_cli.teach import TeachConfig, teach

    teach(TeachConfig(map_dir=tmp_path / "m", scenario_path=small_scenario))
    with pytest.raises(LocalizationError, match="the map has no keyframes"):
        repeat(RepeatConfig(map_dir=tmp_path / "m", trial=1, scenario_path=small_scenario,
                            localization="vision"))


def test_a_crafted_keypoint_placement_is_refused_in_one_short_line():
    """map.json ``keyframes.keypoint_placement`` is the map's text: a 1 MB string was echoed
    whole into the refusal. The message names the file and the value's start; other types
    (a number, a list) are refused the same way."""
    from vtr_cli.errors import MapFormatError
    from vtr_cli.vision.features import placement_warning

    for crafted in ("x" * 1_000_000, 5, ["pyramid-grid"], {"a": 1}):
        with pytest.raises(MapFormatError, match=r"m/map\.json: keyframes\.keypoint_placement") \
                as err:
            placement_warning({"keypoint_placement": crafted}, "m/map.json")
        assert len(str(err.value)) < 400  # the message with 60 characters of the value
    old = {"format": "vtr-keyframes", "version": 2, "count": 3}  # taught before the field
    assert "teach the map again" in placement_warning(old, "m/map.json")  # a warning, no error


def test_a_repeat_where_no_frame_localizes_stops_within_the_dead_reckoning_limits():
    """Issue 15's start without a fix, when no frame ever localizes (a scene the keyframes do
    not know): the robot, which has no pose to carry (its start offset is unknown to it), waits
    where it was put for at most 2 s (the dead-reckoning time limit, ``control.deadreckon``),
    then is lost: stopped, counted as an intervention, the trial unfinished; no step claims a
    pose and the robot never moved."""
    import numpy as np

    from vtr_cli.sim.drive import drive_repeat, drive_teach
    from vtr_cli.sim.scenario import parse_scenario

    sc = parse_scenario(SMALL_SCENARIO)
    v = drive_teach(sc).vertices
    run = drive_repeat(sc, v, 1, 0.5, np.zeros(len(v)), sc.controller, sc.ilc,
                       localizer=lambda t_s, st, vertex, **gate: None, true_vertices=v)
    status = run.steps["status"].tolist()
    assert set(status) == {"lost"} and run.steps["lateral_error_m"].isna().all()
    assert not run.completed and run.interventions == 1
    dt = 1.0 / sc.robot.control_rate_hz
    assert run.steps["time_s"].iloc[-1] <= 2.0 + dt  # the dead-reckoning time limit, 2 s
    xy = run.steps[["true_x_m", "true_y_m"]].to_numpy()
    assert np.abs(xy - xy[0]).max() == 0.0


def test_a_crafted_vertex_spacing_does_not_lift_the_vertex_gap_bound(tmp_path):
    """The map reader refuses a vertex gap over ``vertex_spacing_m`` + 30 m (issue 14: a
    crafted 1e7 m gap stepped the lifted model through it for minutes), but took the spacing
    from the same map.json: a map that says its spacing is 1e7 m passed with the 1e7 m gap.
    The spacing is bounded too (by the frame travel, and so is a scenario's), so the
    bound cannot be lifted by the file it guards."""
    import numpy as np

    from vtr_cli.errors import MapFormatError, ScenarioError
    from vtr_cli.sim.scenario import parse_scenario
    from vtr_cli.store.mapstore import Vertices, load_map, new_map_info, write_map

    s = np.r_[np.arange(10) * 0.2, 1.8 + 1e7 + np.arange(10) * 0.2]
    v = Vertices.planar((np.arange(20) * 1e9).astype(np.int64), s, s, np.zeros(20), np.zeros(20))
    write_map(tmp_path / "m", new_map_info({"kind": "test"}, v, 1e7, 3.5), v)
    with pytest.raises(MapFormatError, match=r"m/map\.json: .*vertex_spacing_m"):
        load_map(tmp_path / "m")
    # what a scenario may set, a map may hold: the simulator's teach makes no map it refuses
    with pytest.raises(ScenarioError, match="vertex_spacing_m"):
        parse_scenario(FAST_SCENARIO + f"[teach]\nvertex_spacing_m = {MAX_FRAME_TRAVEL_M + 1}\n")
    parse_scenario(FAST_SCENARIO + f"[teach]\nvertex_spacing_m = {MAX_FRAME_TRAVEL_M}\n")
    # the bounds as docs/FORMAT.md and the guide's scenario table state them
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    assert f"a spacing over {MAX_FRAME_TRAVEL_M:g} m" in (root / "docs/FORMAT.md").read_text()
    assert f"{MAX_FRAME_TRAVEL_M:g} m" in (root / "docs/guide/scenarios.md").read_text()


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
