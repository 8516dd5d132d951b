"""Relocalization against experiences (issue 15): chained to the taught vertex, ranked, budgeted.

The light of a later pass is mimicked exactly: the same landmarks, their descriptors inverted
(every bit flipped: a Hamming distance of 256 minus the original one, so no ratio test matches
them to the teach keyframe's)."""


import numpy as np
import pytest

from tests.helpers.vision import CAL, SINGLES, T_world_cam, frame, in_other_light, synthetic_map
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.store.experiences import TEACH, NewExperience, update_experiences
from vtr_cli.store.mapstore import load_map
from vtr_cli.vision.reloc import ADD_BELOW_INLIERS, ExperienceCollector, Relocalizer


def test_an_experience_localizes_the_light_the_teach_keyframe_cannot(tmp_path):
    vmap, T_base_cam = synthetic_map(tmp_path)
    teach_only = Relocalizer(vmap, CAL, T_base_cam)
    dusk = in_other_light(frame(T_world_cam(1, 1.0), SINGLES), 1.0)  # 1 m ahead of vertex 0
    assert teach_only.localize(dusk, 0) is None
    # a pass in between: half its features in the new light; it still localizes on the other
    # half, poorly, and becomes the experience of the vertex nearest it (vertex 1, at 0.2 m)
    evening = in_other_light(frame(T_world_cam(1, 0.5), SINGLES), 0.5)
    r = teach_only.localize(evening, 0)
    assert r is not None and r.experience == TEACH and r.inliers < ADD_BELOW_INLIERS
    collector = ExperienceCollector(vmap, T_base_cam)
    collector.offer(evening, r)
    (new,) = collector.new_experiences()
    assert new.vertex == 1
    assert new.T_vertex_keyframe[0, 3] == pytest.approx(0.5 - 0.2, abs=1e-3)
    update_experiences(vmap.experiences, 1, [new], {}, 4)

    vmap = load_map(vmap.path)
    reloc = Relocalizer(vmap, CAL, T_base_cam, experiences=vmap.experiences)
    got = reloc.localize(dusk, 0)
    # the pose to the taught vertex, through the experience's chained landmarks: 1 m ahead of
    # vertex 0 is 0.8 m ahead of vertex 1 (the synthetic frames are exact: 1 mm is rounding)
    assert got is not None and got.experience == next(iter(vmap.experiences.entries))
    assert got.vertex == 1
    np.testing.assert_allclose(got.T_vertex_base[:3, 3], [0.8, 0.0, 0.0], atol=1e-3)


def test_experiences_are_ranked_by_recent_matches_then_recency_within_the_budget(tmp_path):
    vmap, T_base_cam = synthetic_map(tmp_path)
    pts = frame(T_world_cam(0))
    for trial in (2, 3, 4):
        view = NewExperience(0, Keyframe.from_points(pts, pts.xyz), np.eye(4))
        update_experiences(load_map(vmap.path).experiences, trial, [view], {}, 4)
    vmap = load_map(vmap.path)
    ids = {e.trial: e.id for e in vmap.experiences.at(0)}
    reloc = Relocalizer(vmap, CAL, T_base_cam, experiences=vmap.experiences, budget=3)
    # nothing matched yet: the most recent pass first, the next in turn, and the teach keyframe
    assert reloc.ranked(0, 3) == [ids[4], ids[3], TEACH]
    assert reloc.ranked(0, 1) == [ids[4]]  # a neighbour: its best-ranked only
    assert reloc.ranked(1, 3) == [TEACH]  # no experiences there
    # the pass of trial 2 matched the last frames: it comes first
    reloc.recent.extend([(2, 80), (2, 90)])
    assert reloc.ranked(0, 3) == [ids[2], ids[4], TEACH]
    # the teach pass matched better still: it leads, the others in order of rank after it
    reloc.recent.extend([(0, 150), (0, 150)])
    assert reloc.ranked(0, 3) == [TEACH, ids[2], ids[4]]
    assert reloc.ranked(0, 5) == [TEACH, ids[2], ids[4], ids[3]]
    # a frame not taken at once: the next one gives the second place to the next in rank
    pts = frame(T_world_cam(0))
    reloc.localize(in_other_light(pts, 1.0), 0)  # matches nothing
    assert reloc.turn == 1
    assert reloc.ranked(0, 3) == [TEACH, ids[4], ids[3]]
    reloc.turn = 2
    assert reloc.ranked(0, 3) == [TEACH, ids[3], ids[2]]
