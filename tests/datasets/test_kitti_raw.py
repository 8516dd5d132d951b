"""``vtr convert kitti`` on the KITTI raw layout: a drive folder built in tmp_path the way the
KITTI devkit lays it out (date folder with calib_*.txt, image_00/ image_01/ with data/ and
timestamps.txt, oxts/), with ground truth checked against the poses it was made from."""

import math

import cv2
import numpy as np
import pytest

from vtr_cli.convert import R_BASE_OPTICAL, ConvertConfig, convert
from vtr_cli.errors import CalibrationError, LogError
from vtr_cli.geometry import rotation_from_quat
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import detect_stereo, resolve_calibration

FX, CX, CY, BASELINE = 721.5377, 609.5593, 172.854, 0.5372  # 2011_09_26's P_rect_00/01
W, H, N = 1242, 375, 6  # the rectified size of 2011_09_26 (K's principal point lies inside)
LAT0, LON0 = 49.011, 8.423  # Karlsruhe
R_IMU_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # cam in imu
T_IMU_CAM = np.array([1.1, -0.3, 0.7])  # m: the camera's position in the IMU frame


def mat(v) -> str:
    return " ".join(f"{x:.12e}" for x in np.ravel(v))


def imu_path(k: int) -> tuple[float, float, float, float]:
    """x east, y north (m), altitude (m), yaw (rad) of the IMU at frame k: a gentle left arc."""
    yaw = 0.3 + 0.05 * k
    return 10.0 * k * math.cos(yaw), 10.0 * k * math.sin(yaw), 115.0 + 0.1 * k, yaw


def write_drive(root, kind="sync", oxts=True, cx_right=CX):
    date = root / "2011_09_26"
    d = date / f"2011_09_26_drive_0001_{kind}"
    rng = np.random.default_rng(0)
    P0 = [[FX, 0, CX, 0], [0, FX, CY, 0], [0, 0, 1, 0]]
    P1 = [[FX, 0, cx_right, -FX * BASELINE], [0, FX, CY, 0], [0, 0, 1, 0]]
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    for cam, P in (("00", P0), ("01", P1)):
        lines += [f"S_{cam}: 1.392000e+03 5.120000e+02",
                  f"K_{cam}: {mat(np.array(P)[:, :3])}", f"D_{cam}: {mat(np.zeros(5))}",
                  f"R_{cam}: {mat(np.eye(3))}", f"T_{cam}: {mat(np.zeros(3))}",
                  f"S_rect_{cam}: {W:.6e} {H:.6e}", f"R_rect_{cam}: {mat(np.eye(3))}",
                  f"P_rect_{cam}: {mat(P)}"]
    date.mkdir(parents=True)
    (date / "calib_cam_to_cam.txt").write_text("\n".join(lines) + "\n")
    # imu -> velo: identity; velo -> cam: the inverse of the camera's pose in the IMU frame
    (date / "calib_imu_to_velo.txt").write_text(
        f"calib_time: x\nR: {mat(np.eye(3))}\nT: {mat(np.zeros(3))}\n")
    (date / "calib_velo_to_cam.txt").write_text(
        f"calib_time: x\nR: {mat(R_IMU_CAM.T)}\nT: {mat(-R_IMU_CAM.T @ T_IMU_CAM)}\n"
        "delta_f: 0 0\ndelta_c: 0 0\n")
    stamps = [f"2011-09-26 13:02:25.{100_000_000 * k + 964389:09d}" for k in range(N)]
    w, h = (W, H) if kind == "sync" else (1392, 512)  # rectified (S_rect_xx) or raw (S_xx)
    for cam in ("image_00", "image_01"):
        (d / cam / "data").mkdir(parents=True)
        (d / cam / "timestamps.txt").write_text("\n".join(stamps) + "\n")
        for k in range(N):
            cv2.imwrite(str(d / cam / "data" / f"{k:010d}.png"),
                        rng.integers(0, 255, (h, w), dtype=np.uint8))
    if oxts:
        (d / "oxts" / "data").mkdir(parents=True)
        (d / "oxts" / "timestamps.txt").write_text("\n".join(stamps) + "\n")
        er, scale = 6378137.0, math.cos(math.radians(LAT0))
        mx0 = scale * math.radians(LON0) * er
        my0 = scale * er * math.log(math.tan(math.radians(90 + LAT0) / 2))
        for k in range(N):
            x, y, alt, yaw = imu_path(k)
            # the inverse of the devkit's Mercator projection
            lon = math.degrees((mx0 + x) / (scale * er))
            lat = math.degrees(2 * math.atan(math.exp((my0 + y) / (scale * er)))) - 90
            rec = [lat, lon, alt, 0.0, 0.0, yaw] + [0.0] * 24
            (d / "oxts" / "data" / f"{k:010d}.txt").write_text(" ".join(map(repr, rec)))
    return d


def truth(log):
    out = []
    for m in Log(log).messages(["/ground_truth/pose"]):
        p, q = m.msg.pose.position, m.msg.pose.orientation
        T = np.eye(4)
        T[:3, :3] = rotation_from_quat(q.x, q.y, q.z, q.w)
        T[:3, 3] = (p.x, p.y, p.z)
        out.append(T)
    return out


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
