"""The real recordings of ../shared/data: T265 bag, KITTI and EuRoC converted and read back."""

import shutil

import cv2
import numpy as np
import pytest

from tests.helpers.paths import shared
from vtr_cli.commands.convert import ConvertConfig, convert
from vtr_cli.errors import CalibrationError
from vtr_cli.logs.calib import load_calibration
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import StereoStream, detect_stereo, resolve_calibration


def test_t265_bag_without_camera_info_points_to_calib():
    log = Log(shared("t265-ros2"))
    topics = detect_stereo(log)
    assert (topics.left, topics.right) == ("/camera/fisheye1/image_raw",
                                           "/camera/fisheye2/image_raw")
    assert {t.name: t.count for t in log.topics()}["/camera/odom/sample"] == 19
    with pytest.raises(CalibrationError, match="no CameraInfo.*--calib FILE"):
        resolve_calibration(log, topics)
    frame = next(iter(log.messages([topics.left])))
    assert (frame.msg.width, frame.msg.height, frame.msg.encoding) == (848, 800, "mono8")


def test_kitti_converted_and_read_back(tmp_path):
    src = shared("kitti-straight")
    res = convert(ConvertConfig("kitti", src, tmp_path / "kitti.mcap"))
    assert res.pairs == 51 and res.ground_truth_poses == 51
    log = Log(res.log)
    topics = detect_stereo(log)
    cal = resolve_calibration(log, topics)
    assert cal.baseline_m == pytest.approx(0.537, abs=1e-3)
    assert cal.fx_px == pytest.approx(707.0912)
    frames = list(StereoStream(log, topics, cal))
    assert len(frames) == 51
    first = cv2.imread(str(src / "image_l" / "000000.png"), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_array_equal(frames[0].left, first)  # lossless
    poses = [m.msg.pose.position for m in log.messages(["/ground_truth/pose"])]
    # KITTI drives along the camera z axis: base_link x in the converted ground truth
    assert poses[-1].x > 50.0 and abs(poses[-1].y) < 5.0


def test_euroc_converted_rectified_and_read_back(tmp_path):
    src = shared("euroc-static")
    direct = load_calibration([src / "cam0" / "sensor.yaml", src / "cam1" / "sensor.yaml"])
    assert direct.needs_rectification
    assert direct.baseline_m == pytest.approx(0.110, abs=2e-3)
    res = convert(ConvertConfig("euroc", src, tmp_path / "euroc/"))
    log = Log(tmp_path / "euroc")
    topics = detect_stereo(log)
    assert (topics.left, topics.right) == ("/cam0/image_raw", "/cam1/image_raw")
    cal = resolve_calibration(log, topics)
    assert cal.needs_rectification and cal.baseline_m == pytest.approx(direct.baseline_m)
    frames = list(StereoStream(log, topics, cal))
    assert len(frames) == res.pairs == 30
    # rectified: ORB matches between left and right lie on the same rows
    orb = cv2.ORB_create(1500)
    kl, dl = orb.detectAndCompute(frames[0].left, None)
    kr, dr = orb.detectAndCompute(frames[0].right, None)
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(dl, dr)
    dy = np.array([kl[m.queryIdx].pt[1] - kr[m.trainIdx].pt[1] for m in matches])
    assert np.median(np.abs(dy)) < 0.7


def test_euroc_ground_truth_when_present(tmp_path):
    src = shared("euroc-static")
    for cam in ("cam0", "cam1"):  # copied: vtr refuses a link out of a dataset
        shutil.copytree(src / cam, tmp_path / cam)
    gt = tmp_path / "state_groundtruth_estimate0"
    gt.mkdir()
    (gt / "data.csv").write_text("#timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z\n"
                                 "1403715273262142976,0.88,2.14,0.95,0.0605,-0.8285,-0.059,-0.5536\n")
    res = convert(ConvertConfig("euroc", tmp_path, tmp_path / "e.mcap"))
    assert res.ground_truth_poses == 1
    pose = next(iter(Log(tmp_path / "e.mcap").messages(["/ground_truth/pose"]))).msg.pose
    assert pose.position.y == pytest.approx(2.14) and pose.orientation.w == pytest.approx(0.0605)
