"""The map's stereo disparity offset on repeat (issue 12): live points are brought to the
depths the teach keyframes were made with before an experience keeps them."""

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from tests.helpers.vision import CAL, SINGLES, T_world_cam, frame, in_other_light
from vtr_cli.commands.teach import DEFAULT_T_BASE_CAMERA
from vtr_cli.model.camera import at_disparity_offset
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.model.vertices import Vertices
from vtr_cli.sim.vision import VisionLocalizer
from vtr_cli.store.mapstore import load_map, new_map_info, write_map
from vtr_cli.store.table import dump_json
from vtr_cli.vision.reloc import ADD_BELOW_INLIERS

OFFSET_PX = 0.4  # the rig's: its measured disparities read this much short of the true ones


def offset_map(tmp_path, raw: bool = False):
    """A two-vertex map of a rig with OFFSET_PX, the estimate in map.json; camera along
    base_link x. Keyframes at the true depths (the VO's estimate applied, as teach before
    ``keyframes.disparity_offset_px`` left them), or with ``raw`` as teach stores them now:
    the depths as measured, read at the map's offset."""
    T = DEFAULT_T_BASE_CAMERA

    def keyframe(pts):
        return Keyframe.from_points(pts, pts.xyz @ T[:3, :3].T + T[:3, 3])

    T1 = np.eye(4)
    T1[0, 3] = 0.2
    v = Vertices.from_poses([1, 2], [0.0, 0.2], [np.eye(4), T1])
    camera = {"calibration": CAL.to_dict(), "T_base_camera": T.ravel().tolist(),
              "disparity_offset_px": OFFSET_PX}
    info = replace(new_map_info({"kind": "test"}, v, 0.2, 3.5), camera=camera)
    measured = OFFSET_PX if raw else 0.0
    taught = [frame(T_world_cam(0), SINGLES, offset_px=measured),
              frame(T_world_cam(1, 0.2), SINGLES, offset_px=measured)]
    write_map(tmp_path / "m", info, v, keyframes=[keyframe(p) for p in taught],
              keyframes_offset_px=0.0 if raw else None)
    if not raw:  # as a map taught before the key reads: nothing moves
        f = tmp_path / "m" / "map.json"
        doc = json.loads(f.read_text())
        doc.pop("sha256")
        del doc["keyframes"]["disparity_offset_px"]
        f.write_text(dump_json(doc))
    return load_map(tmp_path / "m")


class LiveCamera:
    """A PassCamera's face to VisionLocalizer: a pinhole pair (whose images the test's
    features replace)."""

    camera = SimpleNamespace(params=SimpleNamespace(model="pinhole"))

    def __call__(self, t_s, st):
        return None, None


@pytest.mark.parametrize("raw", [False, True], ids=["keyframes as stored", "raw keyframes"])
def test_an_experience_from_a_live_frame_has_the_teach_keyframes_depths(tmp_path, raw):
    """Experiences are stored at the map's offset (repeat corrects live points to it): they
    agree with the teach keyframes as read, whether those were stored corrected (older maps)
    or raw and moved to the offset on reading."""
    vmap = offset_map(tmp_path, raw)
    assert vmap.info.disparity_offset_px == OFFSET_PX
    # the live frame at vertex 0's pose, its depths as the rig measures them (OFFSET_PX
    # short), half its features in another light: it localizes, poorly, and is kept
    live = in_other_light(frame(T_world_cam(0), SINGLES, offset_px=OFFSET_PX), 0.5)
    loc = VisionLocalizer(vmap, LiveCamera(), experiences=1)
    loc.features = lambda left, right: live
    r = loc(0.0, None, 0)
    assert r is not None and r.vertex == 0 and r.inliers < ADD_BELOW_INLIERS
    (new,) = loc.collector.new_experiences()
    teach_xyz = vmap.keyframes[0].xyz.astype(float)
    got = new.keyframe.xyz.astype(float)
    assert new.vertex == 0 and got.shape == teach_xyz.shape  # the same view, point by point
    # raw, the depths disagree by the offset's share of each disparity (2.7-20 % here); the
    # frames are exact, so what remains is the pose's rounding: a tenth of the least of it
    # bounds it
    T = DEFAULT_T_BASE_CAMERA
    raw = live.xyz @ T[:3, :3].T + T[:3, 3]
    norm = np.linalg.norm(teach_xyz, axis=1)
    raw_gap = np.linalg.norm(raw - teach_xyz, axis=1) / norm
    gap = np.linalg.norm(got - teach_xyz, axis=1) / norm
    assert gap.max() < 0.1 * raw_gap.min()


def test_the_offset_moves_points_along_their_rays_to_the_depth_it_gives():
    """features.at_disparity_offset against the triangulation itself: a point measured at
    disparity d (depth fb / d), corrected by delta, lies at fb / (d + delta) on the same ray."""
    fb = CAL.fx_px * CAL.baseline_m
    d = np.array([2.0, 10.0, 60.0])
    ray = np.array([[0.1, -0.2, 1.0], [-0.3, 0.05, 1.0], [0.0, 0.0, 1.0]])
    got = at_disparity_offset(ray * (fb / d)[:, None], fb, 0.4)
    np.testing.assert_allclose(got, ray * (fb / (d + 0.4))[:, None], rtol=1e-12)
    xyz = ray * 3.0
    assert at_disparity_offset(xyz, fb, 0.0) is xyz  # nothing to do: no copy
