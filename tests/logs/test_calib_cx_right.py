"""Rectified stereo pairs whose right principal point is not the left's (cx_right != cx): what
cv2.stereoRectify gives without CALIB_ZERO_DISPARITY, and what a ROS CameraInfo pair may say in
the right P. Every disparity then carries cx - cx_right px: triangulation takes it off.
Also the right P's other intrinsics and the focal lengths checked on every layout that reads P
(issue 12: the KITTI odometry calib.txt accepted fy 0 and a right P of another fx)."""

import types

import cv2
import numpy as np
import pytest

from vtr_cli.errors import CalibrationError
from vtr_cli.logs.calib import from_camera_infos, load_calibration
from vtr_cli.model.camera import StereoCalibration
from vtr_cli.vision.features import StereoFeatures

W, H = 640, 480
# depth (m) of each band of rows of the synthetic scene: planes facing the cameras, one per
# band, so that no band hides another (disparity is along the rows)
BANDS_M = (3.0, 6.0, 12.0, 24.0)


def scene_pair(cal: StereoCalibration, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The rectified pair ``cal`` describes seeing a textured scene: row band b is a plane at
    depth BANDS_M[b]; a plane point (X, Y) (m, left camera frame) is at u = fx X / z + cx in
    the left image and u = fx (X - baseline) / z + cx_right in the right one. The texture
    (blobs of ~8 px in every band) is sampled bilinearly from one random field."""
    rng = np.random.default_rng(seed)
    field = cv2.GaussianBlur(rng.uniform(0, 255, (1200, 2400)).astype(np.float32), (0, 0), 2.0)
    field = cv2.normalize(field, None, 0, 255, cv2.NORM_MINMAX)
    m_per_texel = 0.004  # at the near plane: a blob (~5 texels) ~ 8 px
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    z = np.asarray(BANDS_M)[np.minimum((v * len(BANDS_M) / H).astype(int), len(BANDS_M) - 1)]
    Y = (v - cal.cy_px) * z / cal.fy_px
    out = []
    for cx, shift_m in ((cal.cx_px, 0.0), (cal.cx_right_px, cal.baseline_m)):
        X = (u - cx) * z / cal.fx_px + shift_m
        # in texels of the field, the texture scaled with depth (blobs alike in every band)
        mx = (X / m_per_texel / (z / BANDS_M[0]) + 1200).astype(np.float32)
        my = (Y / m_per_texel / (z / BANDS_M[0]) + 600).astype(np.float32)
        out.append(np.clip(cv2.remap(field, mx, my, cv2.INTER_LINEAR), 0, 255).astype(np.uint8))
    return out[0], out[1]


def true_depth(cal: StereoCalibration, uv: np.ndarray) -> np.ndarray:
    return np.asarray(BANDS_M)[np.minimum((uv[:, 1] * len(BANDS_M) / H).astype(int),
                                          len(BANDS_M) - 1)]


def depth_errors(cal: StereoCalibration) -> tuple[np.ndarray, np.ndarray]:
    """The disparity error (px) of every triangulated point of the scene, and its band's
    true disparity, away from the bands' edges (a patch there straddles two planes)."""
    pts = StereoFeatures(cal, parallel=False)(*scene_pair(cal))
    band_px = H / len(BANDS_M)
    inner = np.abs((pts.uv[:, 1] + 0.5) % band_px - band_px / 2) < band_px / 2 - 8
    z = true_depth(cal, pts.uv[inner])
    fb = cal.fx_px * cal.baseline_m
    return fb / pts.xyz[inner, 2] - fb / z, fb / z


def rig_rectified_without_zero_disparity() -> StereoCalibration:
    """A real rig's rectification as OpenCV makes it when asked for the largest valid view
    (cv2.stereoRectify with flags 0, not CALIB_ZERO_DISPARITY): two cameras whose principal
    points differ and whose optical axes converge by 1.5 deg give a right cx 48.5 px left of
    the left one."""
    K1 = np.array([[500.0, 0, 330.0], [0, 500.0, 240.0], [0, 0, 1]])
    K2 = np.array([[505.0, 0, 300.0], [0, 505.0, 236.0], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.0, np.radians(-1.5), 0.0]))[0]
    t = np.array([[-0.12], [0.0], [0.0]])
    _, _, P1, P2, *_ = cv2.stereoRectify(K1, np.zeros(5), K2, np.zeros(5), (W, H), R, t,
                                         flags=0, alpha=0)
    info = [types.SimpleNamespace(width=W, height=H, k=P[:, :3].ravel(), d=[0.0] * 5,
                                  r=np.eye(3).ravel(), p=P.ravel(), distortion_model="plumb_bob")
            for P in (P1, P2)]
    cal = from_camera_infos(*info, "/l/camera_info", "/r/camera_info", rectified_topics=True)
    assert abs(cal.cx_right_px - P2[0, 2]) < 1e-9 and abs(P2[0, 2] - P1[0, 2]) > 10
    return cal


def test_a_rectification_without_zero_disparity_triangulates_true_depths():
    """A stereoRectify pair (flags 0) whose right cx is 48.5 px off the left's: each point's
    disparity within 0.25 px of the truth (the sub-pixel refinement's, a parabola through
    one-pixel SSD steps on a bilinear texture: its error is a fraction of a pixel), the median
    within 0.05 px. Taking the principal points as one (before) put every disparity
    cx - cx_right off: depths 3.4x (3 m) to 20x (24 m) too near."""
    cal = rig_rectified_without_zero_disparity()
    err, d = depth_errors(cal)
    assert err.size > 200 and len(np.unique(d)) == len(BANDS_M)  # every band seen
    assert np.abs(err).max() < 0.25 and abs(np.median(err)) < 0.05


def test_a_camera_info_pair_whose_right_p_has_another_cx():
    """A ROS CameraInfo pair as a stereo driver publishes it, the right P's cx 12.5 px left of
    the left's: cx_right is carried (map.json's calibration too) and depths are true (bounds
    as above); a pair of one cx (every older map) triangulates as before."""
    P_l = np.array([[480.0, 0, 322.0, 0], [0, 480.0, 241.0, 0], [0, 0, 1, 0]])
    P_r = P_l.copy()
    P_r[0, 2], P_r[0, 3] = 309.5, -480.0 * 0.2
    info = [types.SimpleNamespace(width=W, height=H, k=P[:, :3].ravel(), d=[0.0] * 5,
                                  r=np.eye(3).ravel(), p=P.ravel(), distortion_model="plumb_bob")
            for P in (P_l, P_r)]
    cal = from_camera_infos(*info, "/l/camera_info", "/r/camera_info", rectified_topics=True)
    assert (cal.cx_px, cal.cx_right_px, cal.disparity_shift_px) == (322.0, 309.5, 12.5)
    assert cal.to_dict()["cx_right_px"] == 309.5
    err, _ = depth_errors(cal)
    assert err.size > 200 and np.abs(err).max() < 0.25 and abs(np.median(err)) < 0.05
    one = StereoCalibration(W, H, 480.0, 480.0, 322.0, 241.0, 0.2, "test")
    assert one.cx_right_px == one.cx_px and one.disparity_shift_px == 0.0


KITTI_P0 = [718.856, 0, 607.1928, 0, 0, 718.856, 185.2157, 0, 0, 0, 1, 0]


def _odometry_calib(tmp_path, p1):
    f = tmp_path / "calib.txt"
    f.write_text(f"P0: {' '.join(map(str, KITTI_P0))}\nP1: {' '.join(map(str, p1))}\n")
    return f


def _p1(change=None):
    """KITTI's right P (baseline 0.537 m), with ``change`` {(row, col): value}."""
    p = np.array(KITTI_P0, dtype=float).reshape(3, 4)
    p[0, 3] = -718.856 * 0.537
    for (i, j), v in (change or {}).items():
        p[i, j] = v
    return p.ravel()


@pytest.mark.parametrize("p0, p1, says", [
    (KITTI_P0[:5] + [0.0] + KITTI_P0[6:], _p1(), "the left P has focal lengths fx 718.856, fy 0"),
    (KITTI_P0, _p1({(1, 1): -718.856}), "the right P has focal lengths"),
    (KITTI_P0, _p1({(0, 0): 800.0}), "the right P's fx, fy, cy"),
    (KITTI_P0, _p1({(1, 1): 700.0}), "the right P's fx, fy, cy"),
    (KITTI_P0, _p1({(1, 2): 190.0}), "the right P's fx, fy, cy"),
], ids=["fy 0", "right fy negative", "right fx", "right fy", "right cy"])
def test_the_odometry_calib_txt_refuses_what_no_rectified_pair_is(tmp_path, p0, p1, says):
    """KITTI odometry calib.txt (issue 12, left alone by review-4, which fixed the raw layout):
    fy 0 was accepted, and a right P with another fx gave the baseline from it (0.472 m for
    0.537). Refused naming the file; a right cx of its own is carried."""
    f = tmp_path / "calib.txt"
    f.write_text(f"P0: {' '.join(map(str, p0))}\nP1: {' '.join(map(str, p1))}\n")
    with pytest.raises(CalibrationError, match=says) as err:
        load_calibration([f], W, H)
    assert str(f) in str(err.value) and "\n" not in str(err.value)
    ok = load_calibration([_odometry_calib(tmp_path, _p1({(0, 2): 600.0}))], W, H)
    assert ok.cx_right_px == 600.0 and abs(ok.baseline_m - 0.537) < 1e-9


def test_a_camera_info_pair_refuses_a_right_p_of_other_intrinsics():
    """The same checks on CameraInfo's P (rectified topics: only P is read)."""
    P_l = np.array([[480.0, 0, 322.0, 0], [0, 480.0, 241.0, 0], [0, 0, 1, 0]])
    P_r = P_l.copy()
    P_r[0, 3], P_r[1, 2] = -96.0, 250.0
    info = [types.SimpleNamespace(width=W, height=H, k=P[:, :3].ravel(), d=[0.0] * 5,
                                  r=np.eye(3).ravel(), p=P.ravel(), distortion_model="plumb_bob")
            for P in (P_l, P_r)]
    with pytest.raises(CalibrationError, match="/r/camera_info: the right P's fx, fy, cy"):
        from_camera_infos(*info, "/l/camera_info", "/r/camera_info", rectified_topics=True)
