"""What ``vtr report``'s figures and table say: speed_vs_trial only for trials at different
speeds, no empty after-blend series, the heading note from the map's own vertex rotation,
interventions marked, the degraded and update-refused columns, and a warning when --compare is
given maps of different routes."""

import logging
import math
import shutil

import numpy as np
import pandas as pd
import pytest

from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.commands import report as report_mod
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.report import IC_LABEL, ReportConfig, report, speeds_differ, summary_table
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.store.mapstore import load_map


def table(**columns) -> pd.DataFrame:
    n = len(next(iter(columns.values())))
    base = {c: [0.1] * n for c in report_mod.SUMMARY_COLUMNS}
    base.update(trial=list(range(1, n + 1)), interventions=[0] * n, law=["p"] * n)
    base.update(columns)
    return pd.DataFrame(base)


def test_one_speed_measured_to_the_micrometre_is_one_speed():
    """4.153472 and 4.153477 m/s (a log's pass repeated) drew a speed_vs_trial of a flat line."""
    assert not speeds_differ(table(speed_mps=[4.153472, 4.153477]))
    assert speeds_differ(table(speed_mps=[0.35, 0.45]))  # one --speed-step apart
    assert not speeds_differ(table(speed_mps=[0.5]))


@pytest.fixture
def drawn(monkeypatch):
    """The figures report() draws, by file name, kept open instead of saved."""
    figs = {}
    monkeypatch.setattr(report_mod, "_save", lambda fig, path, fmt: figs.__setitem__(
        path.name.split(".")[0], fig))
    return figs


def texts(fig) -> list[str]:
    return [t.get_text() for t in fig.findobj(match=lambda a: hasattr(a, "get_text"))]


def labels(fig) -> list[str]:
    return [ln.get_label() for ax in fig.axes for ln in ax.get_lines()]


def test_no_after_blend_series_on_a_route_no_longer_than_the_blend():
    """On a short route the after-blend figures are null: error_vs_trial kept an empty legend
    entry for them; now the series is left out and a note says why."""
    fig = report_mod._error_vs_trial(table(max_lateral_error_after_ic_m=[math.nan] * 3,
                                           max_heading_error_after_ic_deg=[math.nan] * 3))
    assert not any(IC_LABEL in lb for lb in labels(fig))
    assert any("no vertex lies" in t for t in texts(fig))
    fig = report_mod._error_vs_trial(table(max_lateral_error_after_ic_m=[0.2, 0.1, 0.05]))
    assert any(IC_LABEL in lb for lb in labels(fig))


def test_trials_with_interventions_are_marked():
    fig = report_mod._error_vs_trial(table(interventions=[0, 2, 0],
                                           max_lateral_error_m=[0.3, 0.5, 0.1]))
    marks = [ln for ax in fig.axes for ln in ax.get_lines()
             if ln.get_marker() == "x" and ln.get_color() == "red"]
    assert marks and all(list(ln.get_xdata()) == [2] for ln in marks)
    assert "trial with interventions" in labels(fig)


def test_the_heading_note_gives_the_map_s_own_vertex_rotation(tmp_path, drawn):
    """The note said "+-1.75 deg" whatever the map's vertex rotation (typed for 3.5 deg)."""
    (tmp_path / "s.toml").write_text(SMALL_SCENARIO + "[teach]\nvertex_rotation_deg = 5.0\n")
    teach(TeachConfig(map_dir=tmp_path / "m", scenario_path=tmp_path / "s.toml"))
    repeat(RepeatConfig(map_dir=tmp_path / "m", scenario_path=tmp_path / "s.toml", trial=1))
    report(ReportConfig(tmp_path / "m", tmp_path / "r"))
    notes = [t for t in texts(drawn["error_vs_distance"]) if "sawtooth" in t]
    assert notes and "every 5 deg" in notes[0] and "+-2.5 deg" in notes[0], notes


def test_the_table_says_which_trials_finished_degraded_or_kept_the_memory(sim_trial, tmp_path):
    m = shutil.copytree(sim_trial / "map", tmp_path / "m")
    t = summary_table(load_map(m))
    assert {"degraded", "update_refused"} <= set(t.columns)
    assert t["degraded"].tolist() == [False] and not t["update_refused"].fillna(False).any()


def test_compare_warns_of_maps_taught_on_other_routes(sim_trial, tmp_path, caplog):
    """--compare drew unrelated routes in one figure without a word."""
    (tmp_path / "long.toml").write_text(SMALL_SCENARIO.replace(
        "segments = [[3.0, 0.0], [3.0, 0.3], [3.0, 0.0]]", "segments = [[12.0, 0.0]]"))
    teach(TeachConfig(map_dir=tmp_path / "long", scenario_path=tmp_path / "long.toml"))
    repeat(RepeatConfig(map_dir=tmp_path / "long", scenario_path=tmp_path / "long.toml",
                        trial=1))
    same = shutil.copytree(sim_trial / "map", tmp_path / "same")
    with caplog.at_level(logging.WARNING, logger="vtr_cli"):
        report(ReportConfig(None, tmp_path / "c1", compare=(sim_trial / "map", same)))
    assert "another route" not in caplog.text
    with caplog.at_level(logging.WARNING, logger="vtr_cli"):
        report(ReportConfig(None, tmp_path / "c2",
                            compare=(sim_trial / "map", same, tmp_path / "long")))
    assert "long: its route is" in caplog.text and "another route" in caplog.text
    assert np.isfinite(load_map(tmp_path / "long").info.length_m)
