import pandas as pd
import pytest

from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.report import ReportConfig, report
from vtr_cli.errors import OutputExistsError, VtrError


def test_report_draws_figures_and_table(small_map, small_scenario, tmp_path):
    with pytest.raises(VtrError, match="no trials"):
        report(ReportConfig(map_dir=small_map, out_dir=tmp_path / "r0"))
    for t in (1, 2):
        repeat(RepeatConfig(map_dir=small_map, scenario_path=small_scenario, trial=t))
    out = tmp_path / "r"
    res = report(ReportConfig(map_dir=small_map, out_dir=out))
    names = sorted(p.name for p in out.iterdir())
    assert names == ["error_vs_distance.png", "error_vs_trial.png", "path.png", "summary.csv"]
    for p in out.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = pd.read_csv(out / "summary.csv")
    assert table["trial"].tolist() == [1, 2]
    assert {"max_lateral_error_m", "rms_heading_error_deg", "interventions"} <= set(table.columns)
    assert [r["trial"] for r in res.rows] == [1, 2]
    with pytest.raises(OutputExistsError, match="--force"):
        report(ReportConfig(map_dir=small_map, out_dir=out))


def test_speed_figure_when_speeds_differ(small_map, small_scenario, tmp_path):
    repeat(RepeatConfig(map_dir=small_map, scenario_path=small_scenario, trial=1))
    repeat(RepeatConfig(map_dir=small_map, scenario_path=small_scenario, trial=2, speed_mps=0.7))
    report(ReportConfig(map_dir=small_map, out_dir=tmp_path / "r", fmt="svg"))
    assert (tmp_path / "r" / "speed_vs_trial.svg").read_text().lstrip().startswith("<?xml")


def test_force_replaces_the_report_folder_whole(small_map, small_scenario, tmp_path):
    """The review's finding: `report --out DIR --force` wrote its files into DIR, so the plots
    of an earlier report (another format, a figure no longer drawn) stayed beside the new ones.
    The folder is replaced as a whole, and never when it holds files that are not a report's."""
    repeat(RepeatConfig(map_dir=small_map, scenario_path=small_scenario, trial=1))
    out = tmp_path / "r"
    out.mkdir()  # an empty folder: nothing to overwrite, no --force needed
    report(ReportConfig(map_dir=small_map, out_dir=out, fmt="svg"))
    report(ReportConfig(map_dir=small_map, out_dir=out, fmt="png", force=True))
    assert sorted(p.name for p in out.iterdir()) == [
        "error_vs_distance.png", "error_vs_trial.png", "path.png", "summary.csv"]
    assert not list(tmp_path.glob(".tmp-*"))  # no staged folder left
    (out / "notes.txt").write_text("mine")
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(OutputExistsError, match="r: holds 'notes.txt', not a report"):
        report(ReportConfig(map_dir=small_map, out_dir=out, force=True))
    assert sorted(p.name for p in out.iterdir()) == before
    (out / "notes.txt").unlink()
    (out / "sub").mkdir()  # a folder inside is not a report's either
    with pytest.raises(OutputExistsError, match="holds 'sub'"):
        report(ReportConfig(map_dir=small_map, out_dir=out, force=True))
    (out / "sub").rmdir()
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputExistsError, match="f: exists and is not a folder"):
        report(ReportConfig(map_dir=small_map, out_dir=tmp_path / "f", force=True))


def test_a_scenario_file_of_map_json_that_is_no_path_is_left_out():
    """Review 2: report reads map.json's ``source.scenario_file`` as a path for the route's
    zones; a crafted one that is no string (a number) raised TypeError, a traceback. The
    figures go without the zones, as when the file is not there."""
    from types import SimpleNamespace

    from vtr_cli.commands.report import _route

    for bad in (5, ["s.toml"]):
        vmap = SimpleNamespace(info=SimpleNamespace(source={"kind": "sim", "scenario_file": bad}),
                               vertices=SimpleNamespace(tracked=None))
        assert _route(vmap).zones == ()
