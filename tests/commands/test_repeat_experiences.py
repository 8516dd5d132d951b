"""Experiences in the loop (issue 15): repeats in the simulator's later light, closed loop and
on recorded logs.

The small scenario is taught at 11:00 (``[light]``) and repeated at 16:00, 17:00 and 18:00
(``--time-of-day``): at 16:00 the teach keyframes still localize every frame, with few
inliers, so the repeat adds its views; each later hour localizes on the hour before's views,
while at 18:00 (low sun, long shadows, a brighter exposure) the teach keyframes alone lose
more than the issue's 10 % of the frames. The issue's acceptance on both sample
experiments (8 trials an hour apart) is tests/commands/test_repeat_experiences_light.py.
"""

import json
import shutil

import pytest

from tests.helpers.cli import vtr
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.commands.record import RecordConfig, record
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.store.experiences import DEFAULT_PER_VERTEX, NOT_RELOCALIZED, TEACH
from vtr_cli.store.mapstore import MAP_VERSION, load_map
from vtr_cli.store.trials import read_steps

LIGHT = "\n[light]\ntime_of_day_h = 11.0\n"
HOURS = (16.0, 17.0, 18.0)  # trials 1, 2 and 3, an hour apart
RATE_HZ = 5.0  # the recorded logs' frame rate: half the camera's, twice as quick to repeat


@pytest.fixture(scope="module")
def lit(tmp_path_factory):
    """The small scenario in the sun, taught at 11:00 (folder with ``s.toml``, ``teach.mcap``
    and the pristine map ``taught``)."""
    d = tmp_path_factory.mktemp("lit")
    (d / "s.toml").write_text(SMALL_SCENARIO + LIGHT)
    record(RecordConfig(d / "s.toml", d / "teach.mcap"))
    teach(TeachConfig(map_dir=d / "taught", log=d / "teach.mcap"))
    return d


@pytest.fixture(scope="module")
def afternoon(lit):
    """Trials 1-3 (16:00-18:00) with vision in the loop and experiences: (map, results, the
    map's experiences after each trial)."""
    m = shutil.copytree(lit / "taught", lit / "sim-map")
    results, after = [], []
    for t, hour in enumerate(HOURS, 1):
        results.append(repeat(RepeatConfig(map_dir=m, scenario_path=lit / "s.toml", trial=t,
                                           time_of_day_h=hour)))
        after.append(load_map(m).experiences)
    return m, results, after


def test_experiences_keep_a_repeat_at_dusk_localized(afternoon):
    m, results, after = afternoon
    assert tuple(r.time_of_day_h for r in results) == HOURS
    for r in results:
        assert r.completed and r.interventions == 0
        assert r.localized_fraction >= 0.99  # the bound for every trial
        assert r.localization_error_p50_m <= 0.02  # the bound, against the truth
    vmap = load_map(m)
    first = read_steps(vmap, 1)
    # trial 1 had only the teach keyframes; it added views where they matched poorly
    assert set(first["experience_id"]) <= {TEACH, NOT_RELOCALIZED}
    assert results[0].experiences_added > 0 and results[0].experiences_dropped == 0
    assert {e.trial for e in after[0].entries.values()} == {1}
    # the later trials localized on them (the teach keyframes alone lose 18:00: the next test)
    used = 0
    for t in range(2, len(HOURS) + 1):
        ids = read_steps(vmap, t)["experience_id"]
        ids = ids[ids >= 0]
        assert len(ids) > 0 and set(ids) <= set(after[t - 2].entries)
        used += len(ids)
    store = after[-1]
    assert all(len(es) <= DEFAULT_PER_VERTEX for es in store.by_vertex.values())
    assert results[-1].experiences_total == len(store)
    assert results[-1].experiences_bytes == store.bytes
    assert sum(results[t].experiences_dropped for t in range(len(HOURS))) == 0
    assert sum(e.matched_frames for e in store.entries.values()) == used


@pytest.fixture(scope="module")
def recorded(lit):
    """Repeat passes recorded at HOURS (``vtr sim record --pass repeat``)."""
    logs = []
    for t, hour in enumerate(HOURS, 1):
        p = vtr("sim", "record", lit / "s.toml", "--pass", "repeat", "--trial", t,
                "--time-of-day", hour, "--rate", RATE_HZ, "--out", lit / f"repeat-{hour}.mcap")
        assert p.returncode == 0, p.stderr
        logs.append(lit / f"repeat-{hour}.mcap")
    return logs


def test_the_teach_keyframes_alone_lose_the_dusk(lit, recorded, tmp_path):
    """The comparison: the 18:00 pass against the teach keyframes only."""
    m = shutil.copytree(lit / "taught", tmp_path / "map")
    out = json.loads(vtr("repeat", recorded[-1], "--map", m, "--trial", 1, "--experiences", 0,
                         "--json").stdout)
    # the measure of a change of light that matters: >= 10 % of the frames lost
    # against the teach keyframes alone
    assert out["localized_fraction"] <= 0.9
    assert not (m / "experiences").exists()


def test_recorded_repeats_build_experiences_one_after_the_other(lit, recorded, tmp_path):
    """`vtr repeat LOG` on the 16:00, 17:00 and 18:00 passes, one after another, builds
    experiences as the loop does, and the later ones localize on them."""
    m = shutil.copytree(lit / "taught", tmp_path / "map")
    runs = [json.loads(vtr("repeat", log, "--map", m, "--trial", t, "--json").stdout)
            for t, log in enumerate(recorded, 1)]
    assert runs[0]["experiences_added"] > 0
    assert all(r["localized_fraction"] >= 0.99 for r in runs)  # the 99 %
    for t in range(2, len(HOURS) + 1):
        assert (read_steps(load_map(m), t)["experience_id"] >= 0).any()
    info = json.loads(vtr("info", "--map", m, "--json").stdout)
    assert info["format_version"] == MAP_VERSION
    assert info["trials"] == list(range(1, len(HOURS) + 1))
    assert info["experiences_total"] == runs[-1]["experiences_total"] > 0
    assert info["experiences_bytes"] == sum(v["bytes"] for v in info["experiences"])
    trials = {e["trial"] for v in info["experiences"] for e in v["experiences"]}
    assert trials <= set(info["trials"])
    text = vtr("info", "--map", m).stdout
    assert f"experiences: {info['experiences_total']} at" in text
