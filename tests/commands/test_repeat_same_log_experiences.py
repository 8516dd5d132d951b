"""Repeating the same log again adds a view only where no stored view of that vertex matched
(issue 26, defect 5)."""

import shutil

import numpy as np

from tests.helpers.cli import vtr
from tests.helpers.paths import SAMPLE
from tests.helpers.vision import SINGLES, T_world_cam, frame, synthetic_map
from vtr_cli.geometry import PathErrors
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.store.experiences import (
    DEFAULT_PER_VERTEX,
    NewExperience,
    update_experiences,
    views_wanted,
)
from vtr_cli.store.mapstore import load_map
from vtr_cli.vision.reloc import ACCEPT_INLIERS, ExperienceCollector, Relocalization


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


def test_a_frame_counts_for_the_vertex_its_view_is_kept_at(tmp_path):
    """A frame nearer vertex 1 than vertex 0 and matched at once by vertex 0's keyframe (a
    KITTI frame midway between two vertices): its view would be vertex 1's, and vertex 1,
    which holds an experience already, gets no other; taken at once, the place is held."""
    vmap, T_base_cam = synthetic_map(tmp_path)
    update_experiences(vmap.experiences, 1, [_view(1)], {}, DEFAULT_PER_VERTEX)
    vmap = load_map(vmap.path)
    pts = frame(T_world_cam(0), SINGLES)
    ahead = np.eye(4)
    ahead[0, 3] = 0.15  # 0.05 m from vertex 1 (at 0.2 m)
    errors = PathErrors(0.15, 0.0, 0.0)
    collector = ExperienceCollector(vmap, T_base_cam)
    collector.offer(pts, Relocalization(0, ahead, ACCEPT_INLIERS, errors))
    assert collector.new_experiences() == []
    poorly = ExperienceCollector(vmap, T_base_cam)  # not taken at once: a view the map lacks
    poorly.offer(pts, Relocalization(0, ahead, ACCEPT_INLIERS - 1, errors))
    assert [x.vertex for x in poorly.new_experiences()] == [1]


def test_the_same_kitti_log_again_adds_no_view_never_matched(kitti_even_map, tmp_path):
    """The issue's measure on KITTI: kitti-straight's odd frames repeated three times against
    the map of its even frames; trial 2 adds no experience that trial 3 does not match (its
    frames lie midway between the map's vertices, 2.4 m apart)."""
    from tests.helpers.paths import shared
    from vtr_cli.commands.convert import ConvertConfig, convert
    from vtr_cli.commands.repeat import RepeatConfig, repeat

    log = tmp_path / "odd.mcap"
    convert(ConvertConfig("kitti", shared("kitti-straight"), log, first=1, every=2))
    m = shutil.copytree(kitti_even_map, tmp_path / "m")
    for t in (1, 2, 3):
        repeat(RepeatConfig(map_dir=m, trial=t, log=log))
    store = load_map(m).experiences
    assert any(e.trial == 1 for e in store.entries.values())
    never = [e.vertex for e in store.entries.values() if e.trial == 2 and e.matched_frames == 0]
    assert not never, f"experiences of trial 2 never matched at vertices {never}"
