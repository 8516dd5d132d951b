"""Repeating the same log again adds a view only where no stored view of that vertex matched
(issue 26, defect 5)."""

import shutil

import numpy as np

from tests.helpers.cli import vtr
from tests.helpers.paths import SAMPLE
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.store.experiences import NewExperience, views_wanted
from vtr_cli.store.mapstore import load_map


def _view(vertex: int) -> NewExperience:
    kf = Keyframe(np.zeros((1, 2), np.float32), np.zeros((1, 32), np.uint8),
                  np.zeros((1, 3), np.float32))
    return NewExperience(vertex, kf, np.eye(4))


def test_views_are_wanted_only_where_no_stored_view_matched():
    """A vertex with an experience and a fix taken at once gets no other view; one held only by
    its teach keyframe keeps its poorly matched view (for later light)."""
    new = [_view(v) for v in (2, 3, 7, 8)]
    held = {3, 4, 7}.__contains__
    assert [x.vertex for x in views_wanted(new, {3, 4, 8}, held)] == [2, 7, 8]


def test_the_same_log_again_adds_no_view_never_matched(sample_teach, tmp_path):
    """The issue's measure: trial 2 on the log of trial 1 adds no experience that trial 3 (the
    same log once more) does not match (`matched frames 0` in `vtr info --map`)."""
    m = shutil.copytree(sample_teach[0], tmp_path / "m")
    log = SAMPLE / "exp1-repeat.mcap"
    for t in (1, 2, 3):
        p = vtr("repeat", log, "--map", m, "--trial", t, "--json")
        assert p.returncode in (0, 3), p.stderr
    store = load_map(m).experiences
    assert any(e.trial == 1 for e in store.entries.values())  # the views the map lacked
    never = [e.id for e in store.entries.values() if e.trial == 2 and e.matched_frames == 0]
    assert not never, f"{len(never)} experiences of trial 2 never matched"
