import json
import logging
import os
import shutil

import numpy as np
import pandas as pd
import pytest

from tests.helpers.store import edit_steps, steps_frame
from vtr_cli.errors import IlcMemoryError, MapFormatError, TrialError
from vtr_cli.model.memory import Memory
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.table import dump_table
from vtr_cli.store.trials import (
    discard_trials,
    list_trials,
    read_memory,
    read_steps,
    read_summary,
    recover_trials,
    trial_dir,
    trials_to_discard,
    write_trial,
)


def test_numbering_rules(tmp_path):
    assert trials_to_discard([], 1, False, tmp_path) == []
    assert trials_to_discard([1, 2], 3, False, tmp_path) == []
    with pytest.raises(TrialError, match="trial 4 needs trial 3 first.*--trial 3"):
        trials_to_discard([1, 2], 4, False, tmp_path)
    with pytest.raises(TrialError, match="no trials yet.*--trial 1"):
        trials_to_discard([], 2, False, tmp_path)
    with pytest.raises(TrialError, match="exists; pass --force"):
        trials_to_discard([1, 2, 3], 2, False, tmp_path)
    assert trials_to_discard([1, 2, 3], 2, True, tmp_path) == [2, 3]
    with pytest.raises(TrialError, match="start at 1"):
        trials_to_discard([], 0, False, tmp_path)


def test_trial_round_trip_and_memory_identity(small_map):
    vmap = load_map(small_map)
    n = len(vmap.vertices)
    rng = np.random.default_rng(0)
    mem = Memory(vmap.info.map_id, 1, rng.normal(size=n), rng.normal(size=n),
                 np.full(n, np.nan), np.full(n, 0.35), "p", {"gamma_u": 1.0})
    write_trial(vmap, 1, {"speed_mps": 0.35}, steps_frame(), mem)
    assert list_trials(vmap) == [1]
    got = read_memory(vmap, 1)
    np.testing.assert_array_equal(got.omega_ff_radps, mem.omega_ff_radps)
    np.testing.assert_array_equal(got.lateral_error_m, mem.lateral_error_m)
    assert np.isnan(got.heading_error_rad).all()
    np.testing.assert_array_equal(got.speed_mps, mem.speed_mps)
    assert read_summary(vmap, 1)["speed_mps"] == 0.35
    pd.testing.assert_frame_equal(read_steps(vmap, 1), steps_frame())
    assert read_memory(vmap, 0).omega_ff_radps.tolist() == [0.0] * n

    # a memory copied in from another map is refused by its identity
    f = trial_dir(vmap, 1) / "memory.csv"
    f.write_text(f.read_text().replace(vmap.info.map_id, "another-map"))
    with pytest.raises(IlcMemoryError, match="ILC memory of another map"):
        read_memory(vmap, 1)


def test_version_1_memory_reads_with_unknown_learning_speeds(small_map):
    """Memories written before the speed schedule (v1, no speed_mps) still read: their
    feedforward applies as is."""
    vmap = load_map(small_map)
    n = len(vmap.vertices)
    mem = Memory(vmap.info.map_id, 1, np.full(n, 0.1), np.zeros(n), np.zeros(n),
                 np.full(n, 0.35))
    write_trial(vmap, 1, {"speed_mps": 0.35}, steps_frame(), mem)
    f = trial_dir(vmap, 1) / "memory.csv"
    meta = {"map_id": vmap.info.map_id, "trial": 1, "law": "p", "params": {}, "rows": n}
    frame = pd.DataFrame({"vertex_id": range(n), "omega_ff_radps": 0.1, "lateral_error_m": 0.0,
                          "heading_error_rad": 0.0})
    f.write_text(dump_table("vtr-ilc-memory", 1, meta, frame))
    got = read_memory(vmap, 1)
    assert np.isnan(got.speed_mps).all()
    np.testing.assert_array_equal(got.omega_ff_radps, np.full(n, 0.1))


def test_half_written_trial_folders_are_not_trials(small_map):
    vmap = load_map(small_map)
    (vmap.trials_dir / ".tmp-0001-abc").mkdir()  # staged, never renamed into place
    assert list_trials(vmap) == []
    (vmap.trials_dir / "0002").mkdir()  # no summary: damaged after it was written
    with pytest.raises(MapFormatError, match="0002/summary.json: missing"):
        list_trials(vmap)


@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_a_summary_that_is_not_a_regular_file_is_named_so_not_missing(small_map, kind):
    """A trial whose summary.json is a FIFO or a folder was said to be missing, though it is
    there: the message names what it is, and how the trial comes back."""
    vmap = load_map(small_map)
    d = vmap.trials_dir / "0001"
    d.mkdir(parents=True)
    os.mkfifo(d / "summary.json") if kind == "fifo" else (d / "summary.json").mkdir()
    with pytest.raises(MapFormatError, match="0001/summary.json: not a regular file") as e:
        list_trials(vmap)
    assert "move" in str(e.value)


def _mem(vmap, trial, value):
    n = len(vmap.vertices)
    return Memory(vmap.info.map_id, trial, np.full(n, value), np.zeros(n), np.zeros(n),
                  np.full(n, 0.35))


def _three_trials(small_map):
    vmap = load_map(small_map)
    for t in (1, 2, 3):
        write_trial(vmap, t, {"speed_mps": 0.35}, steps_frame(), _mem(vmap, t, 0.1 * t))
    return vmap


def test_a_discard_killed_before_its_replacement_is_undone(small_map):
    # issue 16 item 11: `repeat --trial 2 --force` killed after setting trials 2-3 aside
    vmap = _three_trials(small_map)
    discard_trials(vmap, [2, 3])
    assert list_trials(vmap) == [1]
    done = recover_trials(vmap)
    assert done == [f"restored trials 2-3 that an interrupted `repeat --force` (process "
                    f"{os.getpid()}) had set aside"]
    assert list_trials(vmap) == [1, 2, 3]
    assert read_memory(vmap, 3).omega_ff_radps[0] == pytest.approx(0.3)
    assert sorted(p.name for p in vmap.trials_dir.iterdir()) == ["0001", "0002", "0003"]


def test_a_discard_killed_after_its_replacement_is_completed(small_map):
    vmap = _three_trials(small_map)
    discard_trials(vmap, [2, 3])
    write_trial(vmap, 2, {"speed_mps": 0.35}, steps_frame(), _mem(vmap, 2, 0.7))
    assert "completed the discard of trials 2-3" in recover_trials(vmap)[0]
    assert list_trials(vmap) == [1, 2]
    assert read_memory(vmap, 2).omega_ff_radps[0] == pytest.approx(0.7)  # the new trial 2
    assert sorted(p.name for p in vmap.trials_dir.iterdir()) == ["0001", "0002"]


def test_trials_through_a_link_are_refused(small_map, tmp_path):
    # issue 16 item 6: trials/ a link to a folder outside the map: nothing written there
    outside = tmp_path / "outside"
    outside.mkdir()
    vmap = load_map(small_map)
    vmap.trials_dir.rmdir()
    vmap.trials_dir.symlink_to(outside)
    with pytest.raises(MapFormatError, match="trials: a symbolic link inside the map"):
        load_map(small_map)
    with pytest.raises(MapFormatError, match="symbolic link"):
        write_trial(vmap, 1, {"speed_mps": 0.35}, steps_frame(), _mem(vmap, 1, 0.1))
    assert os.listdir(outside) == []


@pytest.mark.parametrize("field,value", [("speed_mps", "fast"), ("trial", "1"),
                                         ("max_lateral_error_m", [1]), ("ilc", "yes")])
def test_summary_of_wrong_types_is_refused(small_map, field, value):
    # issue 16 item 3: well-formed JSON, right format and version, no checksum, wrong type
    vmap = _three_trials(small_map)
    f = trial_dir(vmap, 1) / "summary.json"
    doc = json.loads(f.read_text())
    doc.pop("sha256", None)
    doc[field] = value
    f.write_text(json.dumps(doc))
    with pytest.raises(MapFormatError, match=f"summary.json: damaged \\('{field}' is"):
        read_summary(vmap, 1)


@pytest.mark.parametrize("field,value", [("params", [1]), ("law", 3), ("trial", 1.5)])
def test_memory_header_of_wrong_types_is_refused(small_map, field, value):
    vmap = _three_trials(small_map)
    f = trial_dir(vmap, 1) / "memory.csv"
    n = len(vmap.vertices)
    meta = {"map_id": vmap.info.map_id, "trial": 1, "law": "p", "params": {}, "rows": n,
            field: value}
    frame = pd.DataFrame({"vertex_id": range(n), "omega_ff_radps": 0.1, "lateral_error_m": 0.0,
                          "heading_error_rad": 0.0, "speed_mps": 0.35})
    f.write_text(dump_table("vtr-ilc-memory", 2, meta, frame))
    with pytest.raises(IlcMemoryError, match=f"memory.csv: damaged \\('{field}' is"):
        read_memory(vmap, 1)


def test_a_trial_folder_under_another_number_is_refused(small_map):
    """A trial folder copied (or renamed) under another number: its documents say trial 1 but it
    sits at trials/0003; every reader names both numbers rather than taking it as trial 3."""
    vmap = _three_trials(small_map)
    shutil.rmtree(trial_dir(vmap, 3))
    shutil.copytree(trial_dir(vmap, 1), trial_dir(vmap, 3))
    assert list_trials(vmap) == [1, 2, 3]
    for read, error, name in ((read_summary, MapFormatError, "summary.json"),
                              (read_steps, MapFormatError, "steps.csv"),
                              (read_memory, IlcMemoryError, "memory.csv")):
        with pytest.raises(error, match=f"0003/{name}: says trial 1, but lies in trials/0003"):
            read(vmap, 3)
    assert read_summary(vmap, 1)["trial"] == 1


def test_a_gap_in_trial_numbers_says_what_is_there_and_what_is_missing(tmp_path):
    """Trials 1, 2 and 4 (3 deleted by hand): no "trial 3 exists", but which trials are there
    and which is missing, for the trial asked and for the next one."""
    with pytest.raises(TrialError) as exc:
        trials_to_discard([1, 2, 4], 3, False, tmp_path)
    msg = str(exc.value)
    assert "exists" not in msg
    assert "trials 1-2 and 4" in msg and "trial 3 is missing" in msg and "--force" in msg
    assert trials_to_discard([1, 2, 4], 3, True, tmp_path) == [4]
    with pytest.raises(TrialError, match=r"holds trials 1-2 and 4; trial 3 is missing"):
        trials_to_discard([1, 2, 4], 5, False, tmp_path)
    with pytest.raises(TrialError, match=r"holds trials 1, 3 and 5-6; trials 2 and 4 are missing"):
        trials_to_discard([1, 3, 5, 6], 7, True, tmp_path)
    # an existing trial still says so, with the trials that would go
    with pytest.raises(TrialError, match="trial 2 exists; pass --force to discard trials 2-4"):
        trials_to_discard([1, 2, 3, 4], 2, False, tmp_path)


def _documented_summary_fields():
    """Every key docs/FORMAT.md names for summary.json, and the keys of its nested objects
    (tests/test_docs.py checks that these are all the writers produce)."""
    from tests.helpers.docs import NAME, documented, summary_records

    rows = documented("trials/NNNN/summary.json")
    top = [k for k in rows if k not in ("format", "version", "sha256")]
    nested = [(k, sub) for k in summary_records() for sub in NAME.findall(rows[k])]
    return top, nested


def test_every_summary_field_is_type_checked(small_map, small_scenario):
    """The review's finding: fields no command reads (seed, degraded_causes, frames, ...) were
    not type-checked. Each documented field, and each key of the nested objects, holding a list
    of a number (the wrong type for every one of them) is refused naming it."""
    from vtr_cli.commands.repeat import RepeatConfig, repeat

    repeat(RepeatConfig(map_dir=small_map, scenario_path=small_scenario, trial=1))
    vmap = load_map(small_map)
    f = trial_dir(vmap, 1) / "summary.json"
    good = json.loads(f.read_text())
    good.pop("sha256")
    top, nested = _documented_summary_fields()
    assert len(top) > 50 and len(nested) > 20  # the table was read, not an empty section
    cases = [((k,), k) for k in top] + [((k, sub), f"{k}.{sub}") for k, sub in nested]
    unchecked = []
    for path, name in cases:
        doc = json.loads(json.dumps(good))
        inner = doc
        for k in path[:-1]:
            inner = inner.setdefault(k, {})
        inner[path[-1]] = [1]
        f.write_text(json.dumps(doc))
        try:
            read_summary(vmap, 1)
        except MapFormatError as exc:
            assert f"summary.json: damaged ('{name}' is [1]" in str(exc), str(exc)
        else:
            unchecked.append(name)
    assert not unchecked, f"not type-checked on read: {unchecked}"
    f.write_text(json.dumps(good))
    assert read_summary(vmap, 1)["trial"] == 1


@pytest.mark.parametrize("column,value,says", [
    ("vertex", "1000000", "vertex 1000000 is not one of the map's"),
    ("vertex", "-1", "vertex -1 is not one of the map's"),
    ("vertex", "2.5", "'vertex' holds"),
    ("lateral_error_m", "far", "'lateral_error_m' holds"),
    ("lateral_error_m", "", None),  # an empty cell of a number column is NaN: not measured
    # issue 29: but a step's time is always known (export wrote -9223372037.1 for a NaN one)
    ("time_s", "", "time_s nan is outside 0 to"),
    ("time_s", "3e9", "time_s 3e[+]09 is outside 0 to"),  # export trial: a struct.error
])
def test_a_step_table_with_checksums_made_anew_is_still_checked(small_map, column, value, says):
    """A crafted steps.csv whose checksums were computed again (crafted-input review): a vertex
    beyond the map was an IndexError in export, report and ilc check; words in a number column
    a ValueError. Refused on read, naming the file, the row and the column."""
    vmap = _three_trials(small_map)
    edit_steps(vmap, 2, column, value)
    if says is None:
        assert np.isnan(read_steps(vmap, 2)[column].iloc[0])
        return
    with pytest.raises(MapFormatError, match=f"0002/steps.csv: damaged \\(.*{says}"):
        read_steps(vmap, 2)


def test_a_trial_folder_of_another_spelling_is_refused(small_map):
    """trials/1 beside trials/0001 (crafted-input review): listed as trial 1 a second time, so
    report drew trial 1 twice. vtr names trial folders with four digits at least: any other
    spelling of a number is refused, naming the folder."""
    vmap = _three_trials(small_map)
    shutil.copytree(trial_dir(vmap, 1), vmap.trials_dir / "1")
    with pytest.raises(MapFormatError, match=r"trials/1: not a trial folder name \(trial 1 is "
                                             r"trials/0001\)"):
        list_trials(vmap)


# Trials a ``repeat --force`` set aside and did not drop (killed between the discard and the
# new trial's write) are not gone: the commands that read a map's trials say so, and how they
# come back, instead of only 'no trials yet'.

def test_trials_set_aside_are_named_by_the_readers(small_map, caplog):
    vmap = _three_trials(small_map)
    discard_trials(vmap, [1, 2, 3])
    with caplog.at_level(logging.WARNING):
        assert list_trials(vmap) == []
    said = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert said == [f"{vmap.trials_dir}: trials 1-3 are set aside by a `vtr repeat --force` "
                    f"(process {os.getpid()}), running or killed: the next `vtr repeat` on "
                    "this map restores them if it was killed before its trial was written"]


def test_a_map_with_nothing_set_aside_says_nothing(small_map, caplog):
    vmap = _three_trials(small_map)
    with caplog.at_level(logging.WARNING):
        assert list_trials(vmap) == [1, 2, 3]
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_a_recorded_setting_outside_the_scenario_bounds_is_refused(small_map):
    """A summary's settings are held to the one table of bounds a scenario's keys have
    (params.py): eq. (2) learns nothing at lookahead 1, which no scenario accepts, so no trial
    records it; before, any integer >= 0 passed."""
    import dataclasses

    from vtr_cli.params import IlcParams

    vmap = load_map(small_map)
    bad = {**dataclasses.asdict(IlcParams()), "lookahead": 1}
    with pytest.raises(TrialError, match=r"'ilc_params.lookahead' is 1, not an integer >= 2 "
                       r"and <= 100"):
        write_trial(vmap, 1, {"speed_mps": 0.35, "ilc_params": bad}, steps_frame(),
                    Memory.empty(vmap.info.map_id, len(vmap.vertices)))
    assert list_trials(vmap) == []
