"""docs/FORMAT.md names every field the writers produce and none they do not (the README and
the user guide: tests/test_user_docs.py).

Run after merging other branches too: a new field in a writer fails here until FORMAT.md
documents it, a documented field no writer produces fails until it is removed."""

import json

import numpy as np
import pandas as pd
import pytest

from tests.helpers.cli import vtr
from tests.helpers.docs import NAME, documented, summary_records
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.commands.ilc_tune import write_tuning
from vtr_cli.commands.repeat import RepeatConfig, SpeedAuto, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.model.vertices import Vertices
from vtr_cli.store.mapstore import load_map, write_map


def check(title: str, produced: set[str], rows: dict[str, str] | None = None) -> None:
    rows = documented(title) if rows is None else rows
    assert not (produced - set(rows)), f"{title}: written but not in FORMAT.md: " \
                                       f"{sorted(produced - set(rows))}"
    assert not (set(rows) - produced), f"{title}: in FORMAT.md but never written: " \
                                       f"{sorted(set(rows) - produced)}"


def check_nested(title: str, key: str, produced: set[str]) -> None:
    """Every key of a nested object (``ilc_params``, ...) is named in its row."""
    row = documented(title)[key]
    missing = produced - set(NAME.findall(row))
    assert not missing, f"{title} {key}: keys not named in FORMAT.md: {sorted(missing)}"


@pytest.fixture(scope="module")
def written(replay, tmp_path_factory):
    """Maps and trials that exercise every writer's optional fields: a simulator map (trials
    with --speed auto and a tuning.json), a log map (a recorded pass repeated, the sim trial
    recorded with --record), a log map with teach gaps."""
    d, sim_rec_map, log_map, _ = replay
    t = tmp_path_factory.mktemp("docs")
    (t / "s.toml").write_text(SMALL_SCENARIO)
    sim_map = t / "sim-map"
    teach(TeachConfig(map_dir=sim_map, scenario_path=t / "s.toml"))
    repeat(RepeatConfig(map_dir=sim_map, scenario_path=t / "s.toml", trial=1,
                        speed_auto=SpeedAuto()))
    write_tuning(sim_map, {"law": "p", "lookahead": 3})
    repeat(RepeatConfig(map_dir=sim_map, scenario_path=t / "s.toml", trial=2))
    # a map whose vertices past the fifth are teach gaps: the trial's maximum lies in them
    vmap = load_map(log_map)
    v = vmap.vertices
    tracked = np.arange(len(v)) < 5
    gapped = t / "gapped"
    write_map(gapped, vmap.info, Vertices(*(getattr(v, f) for f in (
        "stamp_ns", "distance_m", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")), tracked),
        keyframes=[vmap.keyframes[i] for i in range(len(v))])
    assert vtr("repeat", d / "trial1.mcap", "--map", gapped, "--trial", 1).returncode == 0
    return [sim_map, sim_rec_map, log_map, gapped]


def _trials(maps):
    return [t for m in maps for t in sorted((m / "trials").iterdir())]


def test_map_json_fields(written):
    docs = [json.loads((m / "map.json").read_text()) for m in written]
    check("map.json", set().union(*docs))
    for key in ("source", "camera", "keyframes"):
        produced = set().union(*(d[key] for d in docs if isinstance(d.get(key), dict)))
        if key == "source":  # a log map taught from a simulator log names its recording
            produced |= set().union(*(d["source"].get("recorded_by", {}) for d in docs))
        check_nested("map.json", key, produced)


def test_vertices_columns(written):
    cols = set()
    for m in written:
        cols |= set(pd.read_csv(m / "vertices.csv", skiprows=1).columns)
    check("vertices.csv", cols)


def test_summary_fields(written):
    docs = [json.loads((t / "summary.json").read_text()) for t in _trials(written)]
    check("trials/NNNN/summary.json", set().union(*docs))
    for key in summary_records():
        check_nested("trials/NNNN/summary.json", key,
                     set().union(*(d[key] for d in docs if key in d)))


def test_steps_columns_and_meta(written):
    cols, meta = set(), set()
    for t in _trials(written):
        cols |= set(pd.read_csv(t / "steps.csv").columns)
        meta |= set(json.loads((t / "steps.meta.json").read_text()))
    check("trials/NNNN/steps.csv", cols)
    check("trials/NNNN/steps.meta.json", meta)


def test_memory_columns(written):
    cols = set()
    for t in _trials(written):
        cols |= set(pd.read_csv(t / "memory.csv", skiprows=1).columns)
    check("trials/NNNN/memory.csv", cols)


def test_tuning_fields(written):
    check("tuning.json", set(json.loads((written[0] / "tuning.json").read_text())))


def test_every_written_file_reads_back(written):
    """What the writers produce (above: exactly what FORMAT.md documents) reads back whole, now
    that readers refuse an unknown key: map.json with its sections, vertices, keyframes,
    experiences, every trial's summary, steps and memory, tuning.json."""
    from vtr_cli.store.trials import list_trials, read_memory, read_steps, read_summary
    from vtr_cli.tuning import read_tuning

    for m in written:
        vmap = load_map(m)
        if vmap.keyframes is not None:
            assert len(vmap.keyframes[0]) > 0
        for e in list(vmap.experiences.entries)[:1]:
            assert len(vmap.experiences.keyframe(e)) > 0
        for t in list_trials(vmap):
            assert read_summary(vmap, t)["trial"] == t
            assert len(read_steps(vmap, t)) > 0 and read_memory(vmap, t).trial == t
    assert read_tuning(written[0]) == {"law": "p", "lookahead": 3}


def test_keyframe_arrays(written):
    with np.load(sorted((written[2] / "keyframes").iterdir())[0]) as block:
        check("keyframes/block_NNNNNN.npz", set(block.files))
