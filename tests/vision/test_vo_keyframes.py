"""A map's keyframes at its one disparity offset (issue 12, left alone last stop): teach cut
each keyframe with the VO's running offset estimate (the first at 0 px, later ones near the
final value) while map.json names the final one, which repeat brings live points to. Teach now
stores the raw triangulated depths and the map reads every keyframe at its offset."""

import numpy as np

from tests.helpers.vision import CAL, SINGLES, T_world_cam, frame
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.logs.writer import LogWriter, camera_info_fields
from vtr_cli.store.mapstore import load_map

OFFSET_PX = 0.3  # the rig's: its disparities read this much short (test_vo's offset rig)
FRAMES = 12
FB = CAL.fx_px * CAL.baseline_m


def offset_rig_log(path) -> None:
    """A stereo log of FRAMES blank pairs of CAL's size and CameraInfo: the test's features
    (``frame``: exact stereo points of a rig reading OFFSET_PX short) stand in for theirs."""
    info_l = camera_info_fields(CAL.width, CAL.height, CAL.fx_px, CAL.fy_px, CAL.cx_px,
                                CAL.cy_px)
    info_r = camera_info_fields(CAL.width, CAL.height, CAL.fx_px, CAL.fy_px, CAL.cx_px,
                                CAL.cy_px, -FB)
    blank = np.zeros((CAL.height, CAL.width), np.uint8)
    with LogWriter(path) as out:
        for k in range(FRAMES):
            t = 1_000_000_000 + k * 100_000_000
            for side, info in (("left", info_l), ("right", info_r)):
                out.camera_info(f"/stereo/{side}/camera_info", t, f"{side}_optical", info)
                out.image(f"/stereo/{side}/image_rect", t, f"{side}_optical", blank)


def taught_offset_rig(tmp_path, monkeypatch):
    """The offset rig taught into a map by ``vtr teach`` (the features replaced, the rest
    teach's own): the map, and the raw points of each frame (one vertex a frame: 0.5 m steps)."""
    import vtr_cli.vision.features as features

    raw = [frame(T_world_cam(k), SINGLES, offset_px=OFFSET_PX) for k in range(FRAMES)]

    def points_ahead(pairs, decode, cal, **_):
        for pair, pts in zip(pairs, raw, strict=True):
            yield decode(*pair), pts

    monkeypatch.setattr(features, "points_ahead", points_ahead)
    offset_rig_log(tmp_path / "rig.mcap")
    res = teach(TeachConfig(map_dir=tmp_path / "m", log=tmp_path / "rig.mcap"))
    assert res.vo_failures == 0 and res.vertices == FRAMES
    return load_map(tmp_path / "m"), raw


def disparities_as_read(vmap, v: int) -> np.ndarray:
    """fb / z of vertex ``v``'s keyframe landmarks in the left camera, as the map reads them."""
    T_base_cam = np.asarray(vmap.info.camera["T_base_camera"]).reshape(4, 4)
    xyz = vmap.keyframes[v].xyz.astype(np.float64)
    return FB / ((xyz - T_base_cam[:3, 3]) @ T_base_cam[:3, :3])[:, 2]


def test_every_keyframe_is_read_at_the_map_s_offset(tmp_path, monkeypatch):
    """Every keyframe, the first too, has its landmarks at the disparity the map's offset
    gives them. Exact synthetic data: the true disparity is the measured one + 0.3 px, and
    the map's offset (the VO's estimate) lies within 0.01 px of it (test_vo's bound), so each
    landmark's disparity as read is off by that estimate's error and no more (float32
    storage: under 1e-4 px at these 2-15 px). Before, the first keyframe was at 0 px (0.3 px
    off, 2-12 % of its depths) and later ones at the estimate of their frame."""
    vmap, raw = taught_offset_rig(tmp_path, monkeypatch)
    offset = vmap.info.disparity_offset_px
    assert abs(offset - OFFSET_PX) < 0.01
    assert vmap.info.keyframes["disparity_offset_px"] == 0.0  # stored raw
    for v, pts in enumerate(raw):
        true_d = FB / pts.xyz[:, 2] + OFFSET_PX
        err = np.abs(disparities_as_read(vmap, v) - true_d)
        assert err.max() <= abs(offset - OFFSET_PX) + 1e-4, v


def test_a_map_without_the_key_reads_its_keyframes_as_stored(tmp_path, monkeypatch):
    """Maps taught before the key (each keyframe at the running estimate of its frame) read
    as they were written: nothing moves their landmarks."""
    import json

    from vtr_cli.store.table import dump_json

    vmap, raw = taught_offset_rig(tmp_path, monkeypatch)
    f = tmp_path / "m" / "map.json"
    doc = json.loads(f.read_text())
    doc.pop("sha256")
    del doc["keyframes"]["disparity_offset_px"]
    f.write_text(dump_json(doc))
    old = load_map(tmp_path / "m")
    assert old.info.keyframe_depths() is None
    for v, pts in enumerate(raw):
        assert np.allclose(disparities_as_read(old, v), FB / pts.xyz[:, 2], rtol=1e-5)
