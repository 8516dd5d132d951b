"""vtr ilc tune: the ranking on a toy plant with a known best gain, and a real sweep whose best
settings vtr repeat then uses."""

import json
import math

import numpy as np

from tests.helpers.cli import vtr
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.commands.ilc_tune import TuneConfig, rank, summarize, tune
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.tuning import read_tuning


def toy(job):
    """A scalar ILC e' = (1 - g b) e with b = 0.5 and a little noise: g = 2 is deadbeat,
    g > 4 diverges."""
    _, law, gains, trials = job
    g, b = gains["gamma_l"], 0.5
    rng = np.random.default_rng(int(g * 100))
    e, out = 0.4, []
    for _ in range(trials):
        noisy = abs(e) + 0.002 * rng.random()
        out.append({"max_lateral_error_m": noisy, "max_heading_error_deg": 10 * noisy,
                    "max_lateral_error_after_ic_m": noisy,
                    "max_heading_error_after_ic_deg": 10 * noisy,
                    "rms_lateral_error_after_ic_m": noisy / 3, "interventions": 0})
        e *= 1.0 - g * b
    return summarize({"law": law, **gains}, out)


def test_toy_plant_ranking(tmp_path):
    s = tmp_path / "s.toml"
    s.write_text(SMALL_SCENARIO)
    res = tune(TuneConfig(s, "p", trials=6, grid={"gamma_l": (0.5, 1.0, 2.0, 3.0, 5.0)}),
               evaluate=toy)
    order = [r["gamma_l"] for r in res.rows]
    assert res.best["gamma_l"] == 2.0  # deadbeat
    assert order[-1] == 5.0 and not res.rows[-1]["monotonic"]  # |1 - 2.5| > 1: diverges
    assert order.index(1.0) < order.index(0.5)  # faster convergence ranks higher


def test_candidates_the_check_calls_divergent_rank_after_the_others():
    rows = [{"monotonic": True, "reduction": 9.0, "spectral_radius": 1.09},
            {"monotonic": True, "reduction": 5.0, "spectral_radius": 1.01},
            {"monotonic": False, "reduction": 12.0, "spectral_radius": 0.9},
            {"monotonic": True, "reduction": 4.0, "spectral_radius": math.nan}]
    assert [r["reduction"] for r in rank(rows)] == [5.0, 4.0, 9.0, 12.0]


def test_sweep_writes_settings_that_repeat_uses(tmp_path):
    s = tmp_path / "s.toml"
    s.write_text(SMALL_SCENARIO)
    teach(TeachConfig(map_dir=tmp_path / "m", scenario_path=s))
    res = tune(TuneConfig(s, "p", trials=2, jobs=2, map_dir=tmp_path / "m",
                          grid={"gamma_l": (0.3, 0.9), "gamma_h": (1.0,)}))
    assert len(res.rows) == 2 and res.written
    assert read_tuning(tmp_path / "m") == res.best
    r = repeat(RepeatConfig(map_dir=tmp_path / "m", scenario_path=s, trial=1))
    summary = json.loads((tmp_path / "m" / "trials" / "0001" / "summary.json").read_text())
    assert summary["ilc_params"]["gamma_l"] == res.best["gamma_l"] and r.completed
    p = vtr("ilc", "tune", "--sim", tmp_path / "nope.toml")
    assert p.returncode == 2  # click: no such file


def test_a_missing_map_is_refused_before_the_sweep(tmp_path):
    """Issue 13: `--map` was checked only after the whole sweep (16 s)."""
    import pytest

    from vtr_cli.errors import MapFormatError

    s = tmp_path / "s.toml"
    s.write_text(SMALL_SCENARIO)

    def never(job):
        raise AssertionError("the sweep ran before the map was checked")

    with pytest.raises(MapFormatError, match="no such map folder"):
        tune(TuneConfig(s, "p", trials=2, map_dir=tmp_path / "absent"), evaluate=never)


def test_tuning_json_is_validated_like_a_scenario(tmp_path):
    """Issue 14 defect 6: a tuning.json with ``lookahead = 1`` (eq. 2 then learns nothing) or
    an unknown key was applied without the scenario parser's validation."""
    import pytest

    from vtr_cli.errors import ScenarioError
    from vtr_cli.params import IlcParams
    from vtr_cli.tuning import apply_tuning, write_tuning

    write_tuning(tmp_path, {"lookahead": 1})
    with pytest.raises(ScenarioError, match=r"tuning.json: \[ilc\] lookahead must be >= 2"):
        apply_tuning(IlcParams(), tmp_path)
    write_tuning(tmp_path, {"law": "norm-optimal", "no_r": 1e-4})
    tuned = apply_tuning(IlcParams(gamma_l=0.3), tmp_path)
    assert (tuned.law, tuned.no_r, tuned.gamma_l) == ("norm-optimal", 1e-4, 0.3)
    # the speed eq. (2)'s gains are given at (issue 14, the 1.0 m/s goal) is checked too
    write_tuning(tmp_path, {"gain_speed_mps": -0.35})
    with pytest.raises(ScenarioError, match=r"\[ilc\] gain_speed_mps must be >= 0"):
        apply_tuning(IlcParams(), tmp_path)
    write_tuning(tmp_path, {"gain_speed_mps": 0.0})
    assert apply_tuning(IlcParams(), tmp_path).gain_speed_mps == 0.0


def test_the_sweep_reports_progress_per_candidate(tmp_path):
    """Issue 17 item 6: a sweep (16 s and more) says how far it got, once per candidate."""
    s = tmp_path / "s.toml"
    s.write_text(SMALL_SCENARIO)
    calls = []
    tune(TuneConfig(s, "p", trials=3, grid={"gamma_l": (0.5, 1.0, 2.0, 3.0)},
                    progress=lambda done, total: calls.append((done, total))), evaluate=toy)
    assert calls == [(1, 4), (2, 4), (3, 4), (4, 4)]


def test_a_map_in_use_is_refused_before_the_sweep_and_not_written(tmp_path):
    """Issue 14: `vtr ilc tune --map` wrote tuning.json without the map's lock, so a repeat
    running on the map could read the settings half-way (or a tune race another). A map in
    use is refused before the sweep, and tuning.json is left as it was."""
    import pytest

    from vtr_cli.errors import LockError
    from vtr_cli.store.lock import map_lock

    s = tmp_path / "s.toml"
    s.write_text(SMALL_SCENARIO)
    teach(TeachConfig(map_dir=tmp_path / "m", scenario_path=s))

    def never(job):
        raise AssertionError("the sweep ran on a map in use")

    with map_lock(tmp_path / "m"), pytest.raises(LockError, match="in use by vtr process"):
        tune(TuneConfig(s, "p", trials=2, map_dir=tmp_path / "m",
                        grid={"gamma_l": (0.5, 2.0)}), evaluate=never)
    assert read_tuning(tmp_path / "m") is None
    # free, it sweeps and writes
    res = tune(TuneConfig(s, "p", trials=6, map_dir=tmp_path / "m",
                          grid={"gamma_l": (0.5, 2.0)}), evaluate=toy)
    assert read_tuning(tmp_path / "m") == res.best


def test_repeat_reads_tuning_json_once(tmp_path, monkeypatch):
    """Issue 14: repeat read tuning.json to apply it, then again to name it in the summary; a
    file replaced in between was named for settings it did not set. One read serves both."""
    import vtr_cli.tuning as tuning

    s = tmp_path / "s.toml"
    s.write_text(SMALL_SCENARIO)
    teach(TeachConfig(map_dir=tmp_path / "m", scenario_path=s))
    tuning.write_tuning(tmp_path / "m", {"gamma_l": 0.45})
    reads = []
    real = tuning.read_json
    monkeypatch.setattr(tuning, "read_json", lambda path, *a: reads.append(path) or real(path, *a))
    r = repeat(RepeatConfig(map_dir=tmp_path / "m", scenario_path=s, trial=1,
                            localization="truth"))
    assert [p.name for p in reads] == ["tuning.json"]
    assert r.tuning_file == str(tmp_path / "m" / "tuning.json")
    assert r.ilc_params["gamma_l"] == 0.45


def test_every_grid_holds_the_laws_defaults():
    """Issue 14: norm-optimal's grid swept ``no_s`` over 1e-4 .. 1e-2 and ``no_r`` over 1e-5 ..
    1e-3 while the defaults are 0.1 and 0.01 (``no_s`` raised from 0.001 for 1.0 m/s): a sweep
    that cannot return the default cannot say whether anything beats it. Every swept setting's
    grid holds its default, with a value on either side of it."""
    import dataclasses

    from vtr_cli.commands.ilc_tune import GRIDS
    from vtr_cli.params import IlcParams

    defaults = {f.name: f.default for f in dataclasses.fields(IlcParams)}
    for law, grid in GRIDS.items():
        for name, values in grid.items():
            assert defaults[name] in values, (law, name, values)
            assert min(values) < defaults[name] < max(values), (law, name, values)


def test_an_unknown_setting_is_not_written_and_names_the_nearest(tmp_path):
    """write_tuning listed unknown settings without the nearest known one, unlike every other
    "unknown key" message (one rule: validation.nearest)."""
    import pytest

    from vtr_cli.errors import ScenarioError
    from vtr_cli.tuning import write_tuning

    with pytest.raises(ScenarioError, match=r"tuning.json: unknown \[ilc\] setting 'lookahed' "
                       r"\(did you mean 'lookahead'\?\)"):
        write_tuning(tmp_path, {"lookahed": 3})
    assert not (tmp_path / "tuning.json").exists()
