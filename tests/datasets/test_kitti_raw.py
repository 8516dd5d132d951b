"""``vtr convert kitti`` on the KITTI raw layout: a drive folder built in tmp_path the way the
KITTI devkit lays it out (date folder with calib_*.txt, image_00/ image_01/ with data/ and
timestamps.txt, oxts/), with ground truth checked against the poses it was made from."""

import math

import cv2
import numpy as np
import pytest

from tests.helpers.kitti import (
    BASELINE,
    CX,
    CY,
    FX,
    R_IMU_CAM,
    T_IMU_CAM,
    H,
    N,
    W,
    imu_path,
    mat,
    truth,
    write_drive,
)
from vtr_cli.commands.convert import ConvertConfig, convert
from vtr_cli.datasets.common import R_BASE_OPTICAL
from vtr_cli.errors import CalibrationError, LogError
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import detect_stereo, resolve_calibration


def test_a_sync_drive_converts_with_real_stamps_calibration_and_ground_truth(tmp_path):
    d = write_drive(tmp_path)
    res = convert(ConvertConfig("kitti", d, tmp_path / "k.mcap"))
    assert res.pairs == N and res.ground_truth_poses == N
    assert res.baseline_m == pytest.approx(BASELINE, rel=1e-9)
    log = Log(tmp_path / "k.mcap")
    cal = resolve_calibration(log, detect_stereo(log))
    assert not cal.needs_rectification and cal.fx_px == pytest.approx(FX)
    stamps = [m.msg.header.stamp for m in log.messages(["/stereo/left/image_rect"])]
    assert stamps[0].sec == 1317042145 and stamps[0].nanosec == 964389  # 2011-09-26 13:02:25
    assert stamps[1].nanosec == 100_964_389
    # base_link (at the left camera, REP 103) relative to the first frame, from the IMU path
    # and the camera's lever arm: the truth the oxts records were made from
    for k, T in enumerate(truth(tmp_path / "k.mcap")):
        def cam_in_world(j):
            x, y, alt, yaw = imu_path(j)
            T_wi = np.eye(4)
            T_wi[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                            [0, 0, 1]]
            T_wi[:3, 3] = (x, y, alt)
            T_ic = np.eye(4)
            T_ic[:3, :3], T_ic[:3, 3] = R_IMU_CAM @ R_BASE_OPTICAL.T, T_IMU_CAM
            return T_wi @ T_ic
        expected = np.linalg.inv(cam_in_world(0)) @ cam_in_world(k)
        # the Mercator round trip at 49 deg is exact to well under a millimetre over 60 m
        np.testing.assert_allclose(T[:3, 3], expected[:3, 3], atol=1e-3)
        np.testing.assert_allclose(T[:3, :3], expected[:3, :3], atol=1e-9)


def test_an_extract_drive_carries_the_rectification(tmp_path):
    d = write_drive(tmp_path, "extract", oxts=False)
    res = convert(ConvertConfig("kitti", d, tmp_path / "k.mcap"))
    assert res.ground_truth_poses == 0
    log = Log(tmp_path / "k.mcap")
    topics = detect_stereo(log)
    assert topics.left == "/stereo/left/image_raw"
    cal = resolve_calibration(log, topics)
    assert cal.baseline_m == pytest.approx(BASELINE, rel=1e-9)


def test_a_right_principal_point_of_its_own_is_carried_on_both_layouts(tmp_path):
    """A rectified right camera whose cx is not the left's (legitimate: cv2.stereoRectify
    without CALIB_ZERO_DISPARITY) reaches the log's right CameraInfo P and the calibration
    read back from it, on the raw layout (P_rect_01: refused before, as if damaged) and the
    odometry one (calib.txt P1: its cx was dropped, every depth then biased by the
    difference)."""
    d = write_drive(tmp_path / "raw", oxts=False, cx_right=CX - 7.25)
    convert(ConvertConfig("kitti", d, tmp_path / "raw.mcap"))
    odo = tmp_path / "odometry"
    for cam in ("image_0", "image_1"):
        (odo / cam).mkdir(parents=True)
        for k in range(2):
            cv2.imwrite(str(odo / cam / f"{k:06d}.png"), np.zeros((H, W), np.uint8))
    P0 = [FX, 0, CX, 0, 0, FX, CY, 0, 0, 0, 1, 0]
    P1 = [FX, 0, CX - 7.25, -FX * BASELINE, 0, FX, CY, 0, 0, 0, 1, 0]
    (odo / "calib.txt").write_text(f"P0: {mat(P0)}\nP1: {mat(P1)}\n")
    convert(ConvertConfig("kitti", odo, tmp_path / "odo.mcap"))
    for name in ("raw.mcap", "odo.mcap"):
        log = Log(tmp_path / name)
        cal = resolve_calibration(log, detect_stereo(log))
        assert (cal.cx_px, cal.cx_right_px) == pytest.approx((CX, CX - 7.25)), name
        assert cal.baseline_m == pytest.approx(BASELINE, rel=1e-9)


def test_missing_calibration_names_the_file_and_the_option(tmp_path):
    d = write_drive(tmp_path)
    (d.parent / "calib_cam_to_cam.txt").unlink()
    with pytest.raises(CalibrationError, match="--calib"):
        convert(ConvertConfig("kitti", d, tmp_path / "k.mcap"))
    assert not (tmp_path / "k.mcap").exists()


def test_calibration_given_with_calib(tmp_path):
    d = write_drive(tmp_path, oxts=False)
    moved = tmp_path / "elsewhere.txt"
    (d.parent / "calib_cam_to_cam.txt").rename(moved)
    assert convert(ConvertConfig("kitti", d, tmp_path / "k.mcap", calib=moved)).pairs == N


def test_stamps_that_disagree_with_the_images_are_refused(tmp_path):
    d = write_drive(tmp_path)
    f = d / "image_00" / "timestamps.txt"
    f.write_text("\n".join(f.read_text().split("\n")[:3]))
    with pytest.raises(LogError, match="3 stamps for 6 images"):
        convert(ConvertConfig("kitti", d, tmp_path / "k.mcap"))


def test_convert_reports_progress_per_pair(tmp_path):
    """Issue 17 item 6: a conversion (a KITTI sequence is thousands of pairs) says how far it
    got, once per pair written."""
    calls = []
    convert(ConvertConfig("kitti", write_drive(tmp_path), tmp_path / "k.mcap",
                          progress=lambda done, total: calls.append((done, total))))
    assert calls == [(k, N) for k in range(1, N + 1)]
