"""A trial is tied to the trial it learned from: its summary records that trial's number and the
digests of its summary and memory, and a reader refuses a trial whose predecessor is no longer
the one recorded (issue 29: a trial copied from a copy of the map was accepted, as was a history
with a trial replaced; the map_id alone cannot tell copies of one map apart)."""

import json
import shutil

import numpy as np
import pytest

from tests.helpers.store import steps_frame
from vtr_cli.errors import MapFormatError
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.table import dump_json
from vtr_cli.store.trials import Memory, read_summary, trial_dir, write_trial


def _mem(vmap, trial, value):
    n = len(vmap.vertices)
    return Memory(vmap.info.map_id, trial, np.full(n, value), np.zeros(n), np.zeros(n),
                  np.full(n, 0.35))


def _trials(vmap, values):
    """Trials 1.. of ``vmap``, trial t's feedforward ``values[t - 1]`` everywhere."""
    for t, value in enumerate(values, start=1):
        write_trial(vmap, t, {"speed_mps": 0.35}, steps_frame(), _mem(vmap, t, value))


@pytest.fixture
def two_copies(small_map, tmp_path):
    """A map and a copy of it (one map_id), each with trials of its own."""
    copy = load_map(shutil.copytree(small_map, tmp_path / "copy"))
    return load_map(small_map), copy


def _header_sha(f) -> str:
    return json.loads(f.read_text().partition("\n")[0][2:])["sha256"]


def test_a_summary_records_the_trial_it_learned_from(small_map):
    vmap = load_map(small_map)
    _trials(vmap, [0.1, 0.2])
    one = json.loads((trial_dir(vmap, 1) / "summary.json").read_text())
    two = json.loads((trial_dir(vmap, 2) / "summary.json").read_text())
    assert one["version"] == two["version"] == 2
    assert one["learned_from"] == {"trial": 0, "summary_sha256": None, "memory_sha256": None}
    assert two["learned_from"] == {
        "trial": 1, "summary_sha256": one["sha256"],
        "memory_sha256": _header_sha(trial_dir(vmap, 1) / "memory.csv")}
    assert read_summary(vmap, 2)["learned_from"]["trial"] == 1


def test_a_trial_copied_from_a_copy_of_the_map_is_refused(two_copies):
    here, there = two_copies
    _trials(here, [0.1])
    _trials(there, [0.5, 0.6])  # trial 2 there learned from the copy's own trial 1
    shutil.copytree(trial_dir(there, 2), trial_dir(here, 2))
    assert read_summary(here, 1)["trial"] == 1  # the trial it did not learn from still reads
    with pytest.raises(MapFormatError, match=r"0002/summary.json: trial 2 learned from a trial "
                       r"1 that is not this map's") as e:
        read_summary(here, 2)
    assert "summary" in str(e.value) and "--force" in str(e.value) and "\n" not in str(e.value)


def test_a_history_with_a_trial_replaced_is_refused(two_copies):
    here, there = two_copies
    _trials(here, [0.1, 0.2, 0.3])
    _trials(there, [0.5])
    shutil.rmtree(trial_dir(here, 1))
    shutil.copytree(trial_dir(there, 1), trial_dir(here, 1))
    read_summary(here, 1)  # trial 1 learned from nothing: it reads
    with pytest.raises(MapFormatError, match="trial 2 learned from a trial 1 that is not"):
        read_summary(here, 2)
    read_summary(here, 3)  # its own predecessor, trial 2, is the one it learned from


def test_a_replaced_memory_alone_is_refused(two_copies):
    """The summary of the predecessor kept, its memory (the feedforward trial 2 ran with) from
    the copy: the memory's digest tells."""
    here, there = two_copies
    _trials(here, [0.1, 0.2])
    _trials(there, [0.5])
    shutil.copy(trial_dir(there, 1) / "memory.csv", trial_dir(here, 1) / "memory.csv")
    with pytest.raises(MapFormatError, match="trial 2 learned from a trial 1 that is not.*"
                       "memory"):
        read_summary(here, 2)


def test_a_version_1_summary_reads_unchecked_and_holds_no_learned_from(small_map):
    """Summaries written before the record (version 1) read as before; a version-1 summary
    holding the key of version 2 is refused, as map.json's version rule does."""
    vmap = load_map(small_map)
    _trials(vmap, [0.1, 0.2])
    f = trial_dir(vmap, 2) / "summary.json"
    doc = json.loads(f.read_text())
    doc.pop("sha256")
    learned = doc.pop("learned_from")
    f.write_text(dump_json({**doc, "version": 1}))
    assert "learned_from" not in read_summary(vmap, 2)
    f.write_text(dump_json({**doc, "version": 1, "learned_from": learned}))
    with pytest.raises(MapFormatError, match="version 1 has no learned_from"):
        read_summary(vmap, 2)
    f.write_text(dump_json({**doc, "version": 2}))  # version 2 without it: damaged
    with pytest.raises(MapFormatError, match="no 'learned_from'"):
        read_summary(vmap, 2)


def test_vtr_repeat_refuses_to_learn_on_a_history_with_a_trial_replaced(small_map,
                                                                        small_scenario):
    """The real command: trial 3 would learn from a trial 2 whose own predecessor was replaced
    by a copy's: one line naming the file and the fix, exit 1, and nothing written."""
    from tests.helpers.cli import one_line_error, vtr

    copy = shutil.copytree(small_map, small_map.parent / "copy")
    for m, t, speed in ((small_map, 1, 0.5), (small_map, 2, 0.5), (copy, 1, 0.4)):
        assert vtr("repeat", "--sim", small_scenario, "--map", m, "--trial", t,
                   "--speed", speed).returncode == 0
    here = load_map(small_map)
    shutil.rmtree(trial_dir(here, 1))
    shutil.copytree(trial_dir(load_map(copy), 1), trial_dir(here, 1))
    one_line_error(vtr("repeat", "--sim", small_scenario, "--map", small_map, "--trial", 3),
                   1, "0002/summary.json", "trial 2 learned from a trial 1 that is not",
                   "--force")
    assert not trial_dir(here, 3).exists()


def test_a_crafted_learned_from_trial_is_named_in_a_short_line(small_map):
    """learned_from.trial of 4,000 digits (a JSON integer Python parses) was printed whole in
    the error line; it is shown cut, as every other crafted value of a summary is."""
    vmap = load_map(small_map)
    _trials(vmap, [0.1, 0.2])
    f = trial_dir(vmap, 2) / "summary.json"
    doc = json.loads(f.read_text())
    doc.pop("sha256")
    doc["learned_from"]["trial"] = 10**4000
    f.write_text(dump_json(doc))
    with pytest.raises(MapFormatError, match="learned_from names trial 1000") as e:
        read_summary(vmap, 2)
    assert len(str(e.value)) < 400
