"""A repeat log whose rectified stereo pair is not the map's is refused before the repeat
starts, naming the log and what differs (issue 12, defect 7: only fx and the width were
compared)."""

import shutil

import numpy as np
import pytest

from tests.helpers.paths import shared
from vtr_cli.commands.convert import ConvertConfig, convert
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.errors import LogError
from vtr_cli.loop.logsource import check_same_rectification
from vtr_cli.model.camera import StereoCalibration
from vtr_cli.vision.reloc import REPROJECTION_PX

FRAMES = 8  # enough for a map of a few vertices (KITTI moves ~1.2 m a frame)


def kitti_copy(dst, calib=None, crop_px=0):
    """The first FRAMES pairs of kitti-straight in ``dst``; ``calib`` edits the two 3x4
    projection matrices (left, right), ``crop_px`` cuts columns off the right of each image."""
    import cv2

    src = shared("kitti-straight")
    for sub in ("image_l", "image_r"):
        (dst / sub).mkdir(parents=True)
        for f in sorted((src / sub).iterdir())[:FRAMES]:
            if crop_px:
                img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
                cv2.imwrite(str(dst / sub / f.name), img[:, :img.shape[1] - crop_px])
            else:
                shutil.copyfile(f, dst / sub / f.name)
    P = np.loadtxt(src / "calib.txt").reshape(2, 3, 4)
    if calib is not None:
        calib(P)
    np.savetxt(dst / "calib.txt", P.reshape(2, 12))
    (dst / "poses.txt").write_text("".join(
        (src / "poses.txt").read_text().splitlines(keepends=True)[:FRAMES]))
    return dst


@pytest.fixture(scope="module")
def taught(tmp_path_factory):
    d = tmp_path_factory.mktemp("rect")
    convert(ConvertConfig("kitti", kitti_copy(d / "src"), d / "teach.mcap"))
    teach(TeachConfig(map_dir=d / "map", log=d / "teach.mcap"))
    return d


def shift_cx(px):
    def edit(P):
        P[:, 0, 2] += px
    return edit


def scale_baseline(k):
    def edit(P):
        P[1, 0, 3] *= k
    return edit


def shift_fy(px):
    def edit(P):
        P[:, 1, 1] += px
    return edit


@pytest.mark.parametrize("what, calib, crop", [
    ("cx_px", shift_cx(2.0), 0),  # twice the 1 px (half the relocalization threshold)
    ("baseline_m", scale_baseline(1.03), 0),  # 3 %: three times the 1 % drift goal
    ("fy_px", shift_fy(6.0), 0),  # moves the bottom row by 6 * 185 / 707 = 1.6 px > 1 px
    ("width", None, 2),
])
def test_a_repeat_log_rectified_otherwise_is_refused(taught, tmp_path, what, calib, crop):
    log = tmp_path / "repeat.mcap"
    convert(ConvertConfig("kitti", kitti_copy(tmp_path / "src", calib, crop), log))
    with pytest.raises(LogError, match=rf"{log}: its rectified stereo pair is not the map's.*"
                                       rf"{what}"):
        repeat(RepeatConfig(map_dir=taught / "map", trial=1, log=log))
    assert not (taught / "map" / "trials").exists() or not any((taught / "map" / "trials")
                                                                .iterdir())


def test_the_same_camera_recalibrated_within_the_tolerances_repeats(taught, tmp_path):
    """cx 0.3 px off moves every projection 0.3 px: within half the inlier threshold."""
    log = tmp_path / "repeat.mcap"
    convert(ConvertConfig("kitti", kitti_copy(tmp_path / "src", shift_cx(0.3)), log))
    r = repeat(RepeatConfig(map_dir=taught / "map", trial=1, log=log))
    assert r.localized_fraction > 0.5


def test_the_tolerances_follow_the_image_and_the_threshold():
    taught = StereoCalibration(640, 480, 500.0, 500.0, 320.0, 240.0, 0.12, "map").to_dict()
    half = REPROJECTION_PX / 2
    # fx moving the image's edge (320 px from the centre) by just under / over half the
    # threshold
    for k, ok in ((0.99, True), (1.01, False)):
        fx = 500.0 + k * half / 320 * 500
        cal = StereoCalibration(640, 480, fx, 500.0, 320.0, 240.0, 0.12, "log")
        if ok:
            check_same_rectification(taught, cal, "log.mcap")
        else:
            with pytest.raises(LogError, match="log.mcap: .*fx_px"):
                check_same_rectification(taught, cal, "log.mcap")
    cal = StereoCalibration(640, 481, 500.0, 500.0, 320.0, 240.0, 0.1215, "log")
    with pytest.raises(LogError, match="height 480 vs 481; baseline_m 0.12 vs 0.1215"):
        check_same_rectification(taught, cal, "log.mcap")


def test_a_right_principal_point_not_the_maps_is_refused():
    """The right cx is what triangulation takes off every disparity (cx_right_px): a log's
    that differs from the map's by more than cx's tolerance gives depths that disagree with
    the keyframes'. A map that predates the key was taught as if it were the left cx (its
    offset then absorbed the difference: review 5, applied twice by a repeat otherwise)."""
    half = REPROJECTION_PX / 2
    old = StereoCalibration(640, 480, 500.0, 500.0, 320.0, 240.0, 0.12, "map").to_dict()
    del old["cx_right_px"]
    own = StereoCalibration(640, 480, 500.0, 500.0, 320.0, 240.0, 0.12, "map",
                            cx_right_px=330.0).to_dict()
    for k, ok in ((0.99, True), (1.01, False)):
        for taught, cx_right in ((old, 320.0), (own, 330.0)):
            cal = StereoCalibration(640, 480, 500.0, 500.0, 320.0, 240.0, 0.12, "log",
                                    cx_right_px=cx_right + k * half)
            if ok:
                check_same_rectification(taught, cal, "log.mcap")
            else:
                with pytest.raises(LogError, match="log.mcap: .*cx_right_px"):
                    check_same_rectification(taught, cal, "log.mcap")
