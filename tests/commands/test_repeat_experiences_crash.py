"""Issue 15: a repeat's experiences go in with its trial. They are staged before the trial's
folder is written and swapped in after it; a repeat killed in between leaves a staged set that
the next repeat puts in place (its trial is there, with the set's id) or deletes (it is not),
so that the map never holds experiences of a trial that does not exist, nor a trial without
the experiences it added."""

import dataclasses
import shutil
from collections import Counter

import numpy as np

from tests.helpers.crash import KILLED, killed_at
from tests.helpers.store import keyframe
from vtr_cli.commands import repeat as repeat_mod
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.store.experiences import (
    EXPERIENCES_DIR,
    TRIAL_FILE,
    NewExperience,
    recover_experiences,
    update_experiences,
)
from vtr_cli.store.lock import map_lock
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.table import read_json
from vtr_cli.store.trials import list_trials, read_summary, recover_trials


class _Views:
    """A collector as a vision repeat leaves it: new views of vertices 3 and 5, and frames
    localized on the experience of vertex 3."""

    def __init__(self, matched_id: int):
        self.matched = Counter({matched_id: 4})

    def new_experiences(self):
        return [NewExperience(v, keyframe(10 + v), np.eye(4)) for v in (3, 5)]


def experiences(m):
    """What a map's experiences hold, by content (block bytes differ with the zip's time)."""
    store = load_map(m).experiences
    return {i: (e, store.keyframe(i).desc.tobytes(), store.pose(i).tobytes())
            for i, e in store.entries.items()}


def test_a_repeat_killed_at_every_write_keeps_its_trial_and_experiences_together(
        sim_teach, tmp_path, monkeypatch):
    src = shutil.copytree(sim_teach / "map", tmp_path / "src")
    cfg = {"scenario_path": sim_teach / "s.toml", "localization": "truth"}
    repeat(RepeatConfig(map_dir=src, trial=1, **cfg))
    vmap = load_map(src)
    vmap.upgrade()
    update_experiences(vmap.experiences, 1, [NewExperience(3, keyframe(1), np.eye(4))], {}, 4)
    (e3,) = load_map(src).experiences.at(3)
    real = repeat_mod._run_sim
    cached = []

    def run_with_views(*args):  # the loop once (truth: fast), then what vision would offer
        if not cached:
            cached.append(dataclasses.replace(real(*args), collector=_Views(e3.id)))
        return cached[0]

    monkeypatch.setattr(repeat_mod, "_run_sim", run_with_views)
    done = shutil.copytree(src, tmp_path / "done")
    repeat(RepeatConfig(map_dir=done, trial=2, **cfg))  # not killed: the new state
    old, new = experiences(src), experiences(done)
    assert len(new) == 3 and new[e3.id][0].matched_frames == 4  # the trial changed them
    outcomes = Counter()
    point = 0
    while True:
        point += 1
        m = shutil.copytree(src, tmp_path / f"m{point}")
        rc = killed_at(point, lambda m=m: repeat(RepeatConfig(map_dir=m, trial=2, **cfg)))
        if rc == 0:
            break  # past its last write: every point has been tried
        assert rc == KILLED
        staged = [p.name for p in m.iterdir() if p.name.startswith(".tmp-experiences")]
        with map_lock(m):  # what the next repeat does first
            vmap = load_map(m)
            recover_trials(vmap)
            repeat_mod._recover_experiences(vmap)
        vmap = load_map(m)
        if list_trials(vmap) == [1]:
            assert experiences(m) == old, point
            outcomes["old"] += 1
        else:
            assert list_trials(vmap) == [1, 2], point
            assert experiences(m) == new, point
            mark = read_json(m / EXPERIENCES_DIR / TRIAL_FILE, "vtr-experiences-trial", 1,
                             ValueError, "")
            assert mark["trial"] == 2
            assert mark["set_id"] == read_summary(vmap, 2)["experiences_set_id"]
            outcomes["new, swapped in by the next run" if staged else "new"] += 1
        assert not [p.name for p in m.iterdir() if p.name.startswith(".")], point
        shutil.rmtree(m)
    # the kills spanned the window: before the trial, between it and the swap, after
    assert set(outcomes) == {"old", "new", "new, swapped in by the next run"}, outcomes


def test_a_staged_set_that_is_not_ours_is_deleted_without_reading_it(tmp_path):
    """A crafted leftover (trial.json a FIFO, or a link) is deleted, never read or swapped in;
    a live process's staged set is left alone."""
    import os
    import subprocess

    p = subprocess.Popen(["true"])
    p.wait()
    dead = p.pid
    fifo = tmp_path / f".tmp-experiences-{dead}-abcdefgh"
    fifo.mkdir()
    os.mkfifo(fifo / TRIAL_FILE)
    link = tmp_path / f".tmp-experiences-{dead}-ijklmnop"
    link.mkdir()
    (link / TRIAL_FILE).symlink_to(tmp_path / "elsewhere.json")
    live = tmp_path / f".tmp-experiences-{os.getpid()}-qrstuvwx"
    live.mkdir()
    assert recover_experiences(tmp_path, lambda: (1, "x")) == []
    assert sorted(q.name for q in tmp_path.iterdir()) == [live.name]
