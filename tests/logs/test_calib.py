"""Fisheye stereo and Kalibr calibration: rectification checked against the geometry of points
projected through OpenCV's fisheye model (the cameras' truth), every route in (CameraInfo, ROS
YAML, Kalibr camchain) and every kind of bad calibration."""

import json
import math
import types

import cv2
import numpy as np
import pytest

from tests.helpers.calib import EUROC_CAMCHAIN
from vtr_cli.errors import CalibrationError
from vtr_cli.logs.calib import (
    Rectifier,
    from_camera_infos,
    kalibr_camchain,
    load_calibration,
    rectify_pair,
)
from vtr_cli.model.camera import MAX_IMAGE_SIDE, CameraModel

# a RealSense T265-like pair: 848x800 fisheye, 64 mm baseline, slightly toed in
W, H = 848, 800
K_L = np.array([[285.7, 0.0, 424.3], [0.0, 285.9, 400.1], [0.0, 0.0, 1.0]])
K_R = np.array([[284.9, 0.0, 421.8], [0.0, 285.1, 398.7], [0.0, 0.0, 1.0]])
D_L = np.array([-0.0063, 0.0412, -0.0388, 0.0068])
D_R = np.array([-0.0059, 0.0398, -0.0371, 0.0063])
BASELINE_M = 0.064


def _rot(rx_deg: float, ry_deg: float, rz_deg: float) -> np.ndarray:
    return cv2.Rodrigues(np.radians([rx_deg, ry_deg, rz_deg]))[0]


def _T(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


T_RL = _T(_rot(0.4, -0.8, 0.3), [-BASELINE_M, 0.0008, -0.0005])  # X_right = T X_left


def _cams(model: str = "equidistant"):
    P = lambda K: np.hstack([K, np.zeros((3, 1))])  # noqa: E731
    return (CameraModel(W, H, K_L, D_L, np.eye(3), P(K_L), model),
            CameraModel(W, H, K_R, D_R, np.eye(3), P(K_R), model))


def _points(n: int = 60, seed: int = 3) -> np.ndarray:
    """Points 1.5-6 m ahead of the left camera within +-35 deg of its axis."""
    rng = np.random.default_rng(seed)
    az, el = rng.uniform(-0.6, 0.6, n), rng.uniform(-0.6, 0.6, n)
    d = rng.uniform(1.5, 6.0, n)
    rays = np.column_stack([np.tan(az), np.tan(el), np.ones(n)])
    return rays / np.linalg.norm(rays, axis=1, keepdims=True) * d[:, None]


def _fisheye_pixels(X_cam: np.ndarray, K, D) -> np.ndarray:
    """Where the true fisheye camera images the points (its own frame)."""
    uv, _ = cv2.fisheye.projectPoints(X_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    return uv.reshape(-1, 2)


def _rectified(cal, X_left: np.ndarray):
    """The points' rectified pixels in the left and right images of ``cal``, found from the raw
    fisheye pixels through the calibration's own model, R and P."""
    X_right = X_left @ T_RL[:3, :3].T + T_RL[:3, 3]
    out = []
    for cam, X, K, D in ((cal.left, X_left, K_L, D_L), (cal.right, X_right, K_R, D_R)):
        raw = _fisheye_pixels(X, K, D).reshape(-1, 1, 2)
        out.append(cv2.fisheye.undistortPoints(raw, cam.K, cam.D, R=cam.R,
                                               P=cam.P[:3, :3]).reshape(-1, 2))
    return out


def _check_stereo_geometry(cal, X_left: np.ndarray) -> None:
    """Rectified: the two images of a point lie on one row, and the disparity triangulates it at
    its true range (the range does not depend on the rectifying rotation)."""
    uv_l, uv_r = _rectified(cal, X_left)
    # fisheye undistortion is iterative: agreement to a few hundredths of a pixel is its
    # convergence, far below the ~0.3 px a feature detector locates a corner to
    assert np.max(np.abs(uv_l[:, 1] - uv_r[:, 1])) < 0.05
    disparity = uv_l[:, 0] - uv_r[:, 0]
    Z = cal.fx_px * cal.baseline_m / disparity
    X = (uv_l[:, 0] - cal.cx_px) * Z / cal.fx_px
    Y = (uv_l[:, 1] - cal.cy_px) * Z / cal.fy_px
    rng = np.linalg.norm(np.column_stack([X, Y, Z]), axis=1)
    # 0.05 px of disparity error at 6 m and f * B ~ 27 px m is ~1 % of range; the points
    # are noise-free, so the bound is the undistortion's convergence again
    np.testing.assert_allclose(rng, np.linalg.norm(X_left, axis=1), rtol=0.01)


def test_fisheye_pair_is_rectified_to_a_pinhole_pair_at_the_asked_fov():
    left, right = _cams()
    for fov in (70.0, 100.0):
        cal = rectify_pair(left, right, T_RL, "test", fov_deg=fov)
        assert cal.needs_rectification and cal.rectified_fov_deg == fov
        # a pinhole of that horizontal field of view: the image's half width at tan(fov / 2)
        assert cal.fx_px * math.tan(math.radians(fov / 2)) == pytest.approx(W / 2)
        assert cal.baseline_m == pytest.approx(np.linalg.norm(T_RL[:3, 3]), rel=1e-9)
        _check_stereo_geometry(cal, _points())
    assert cal.to_dict()["distortion_model"] == "equidistant"
    assert cal.to_dict()["rectified_fov_deg"] == 100.0


def test_default_fov_is_90_deg_or_less_than_a_narrow_fisheye_sees():
    left, right = _cams()
    assert rectify_pair(left, right, T_RL, "t").rectified_fov_deg == 90.0
    # a long focal length: the fisheye sees 2 * atan(424 / 600) ~ 70 deg across
    narrow = [CameraModel(W, H, np.diag([600.0, 600.0, 1.0]) + np.array(
        [[0, 0, 424.0], [0, 0, 400.0], [0, 0, 0]]), np.zeros(4), np.eye(3), c.P,
        "equidistant") for c in (left, right)]
    cal = rectify_pair(*narrow, T_RL, "t")
    seen = math.degrees(2 * (W / 2) / 600.0)  # equidistant, no distortion: theta = r / f
    assert cal.rectified_fov_deg == pytest.approx(0.9 * seen, abs=0.1)
    with pytest.raises(CalibrationError, match="wider than the fisheye"):
        rectify_pair(*narrow, T_RL, "t", fov_deg=85.0)


def _rectified_blobs(cal, X_left: np.ndarray):
    """Render fisheye images of bright dots at the points, rectify them with Rectifier, and
    return the dots' centroids in the rectified left image."""
    imgs = []
    X_right = X_left @ T_RL[:3, :3].T + T_RL[:3, 3]
    for X, K, D in ((X_left, K_L, D_L), (X_right, K_R, D_R)):
        img = np.zeros((H, W), np.float32)
        for u, v in _fisheye_pixels(X, K, D):
            x0, y0 = int(round(u)), int(round(v))
            ys, xs = np.mgrid[y0 - 6:y0 + 7, x0 - 6:x0 + 7]
            img[ys, xs] += 255 * np.exp(-((xs - u) ** 2 + (ys - v) ** 2) / (2 * 1.6 ** 2))
        imgs.append(np.clip(img, 0, 255).astype(np.uint8))
    rect_l, _ = Rectifier(cal)(*imgs)
    n, _, stats, cents = cv2.connectedComponentsWithStats((rect_l > 40).astype(np.uint8))
    return cents[1:]


def test_rectifier_maps_fisheye_images_to_the_pinhole_of_the_asked_fov():
    """Parallel cameras: the rectified left camera is the raw one's frame, so each dot must sit
    where an ideal pinhole of the asked field of view images its point (independent of the
    calibration code)."""
    left, right = _cams()
    T = _T(np.eye(3), [-BASELINE_M, 0.0, 0.0])
    fov = 80.0
    cal = rectify_pair(left, right, T, "t", fov_deg=fov)
    az, el = np.meshgrid(np.linspace(-0.6, 0.6, 6), np.linspace(-0.5, 0.5, 5))  # tan: in view
    X = np.column_stack([az.ravel(), el.ravel(), np.ones(az.size)]) * np.linspace(
        1.5, 6.0, az.size)[:, None]
    f = (W / 2) / math.tan(math.radians(fov / 2))
    expected = np.column_stack([(W - 1) / 2 + f * X[:, 0] / X[:, 2],
                                (H - 1) / 2 + f * X[:, 1] / X[:, 2]])
    cents = _rectified_blobs(cal, X)
    assert len(cents) == len(expected)
    d = np.linalg.norm(cents[:, None, :] - expected[None, :, :], axis=2).min(axis=0)
    print(f"dot position error: max {np.max(d):.3f} px")
    # a dot's centroid after bilinear remapping on 1/32 px fixed-point maps moves by well
    # under half a pixel; the wrong model (plumb_bob) misplaces them by tens of pixels
    assert np.max(d) < 0.5


def _camera_info(cam: CameraModel, R: np.ndarray, P: np.ndarray, model: str):
    return types.SimpleNamespace(width=cam.width, height=cam.height, k=cam.K.ravel(),
                                 d=cam.D, r=R.ravel(), p=P.ravel(), distortion_model=model)


def _ros_stereo_calibration():
    """K, D, R, P of both cameras as ROS camera_calibration (fisheye) would write them."""
    left, right = _cams()
    R1, R2, P1, P2, _ = cv2.fisheye.stereoRectify(
        K_L, D_L, K_R, D_R, (W, H), T_RL[:3, :3], T_RL[:3, 3], flags=cv2.CALIB_ZERO_DISPARITY)
    return left, right, (R1, P1), (R2, P2)


def test_equidistant_camera_info_is_rectified_as_fisheye_not_plumb_bob():
    """Issue 17 item 5: an equidistant CameraInfo was rectified as plumb_bob."""
    left, right, (R1, P1), (R2, P2) = _ros_stereo_calibration()
    cal = from_camera_infos(_camera_info(left, R1, P1, "equidistant"),
                            _camera_info(right, R2, P2, "equidistant"), "/l", "/r", False,
                            fov_deg=95.0)
    assert cal.left.fisheye and cal.rectified_fov_deg == 95.0
    _check_stereo_geometry(cal, _points())
    # the same pair read as plumb_bob (as before) puts the points at wrong ranges
    wrong = from_camera_infos(_camera_info(left, R1, P1, "plumb_bob"),
                              _camera_info(right, R2, P2, "plumb_bob"), "/l", "/r", False)
    X = _points()
    uv_l, uv_r = (cv2.undistortPoints(_fisheye_pixels(Xc, K, D).reshape(-1, 1, 2), c.K, c.D,
                                      R=c.R, P=c.P[:3, :3]).reshape(-1, 2)
                  for c, Xc, K, D in ((wrong.left, X, K_L, D_L),
                                      (wrong.right, X @ T_RL[:3, :3].T + T_RL[:3, 3], K_R, D_R)))
    Z = wrong.fx_px * wrong.baseline_m / (uv_l[:, 0] - uv_r[:, 0])
    ray = np.column_stack([(uv_l - [wrong.cx_px, wrong.cy_px]) / wrong.fx_px, np.ones(len(Z))])
    rng = np.linalg.norm(ray, axis=1) * Z
    assert np.max(np.abs(rng / np.linalg.norm(X, axis=1) - 1)) > 0.1


def test_fisheye_camera_info_without_extrinsic_points_to_camchain():
    left, right = _cams()
    with pytest.raises(CalibrationError, match="without the stereo extrinsic.*camchain"):
        from_camera_infos(_camera_info(left, np.eye(3), left.P, "equidistant"),
                          _camera_info(right, np.eye(3), right.P, "equidistant"), "/l", "/r",
                          False)


def _yaml_camera(path, cam: CameraModel, R, P, model: str) -> None:
    fmt = lambda a: ", ".join(f"{v:.12g}" for v in np.ravel(a))  # noqa: E731
    path.write_text(
        f"image_width: {cam.width}\nimage_height: {cam.height}\ncamera_name: c\n"
        f"camera_matrix: {{rows: 3, cols: 3, data: [{fmt(cam.K)}]}}\n"
        f"distortion_model: {model}\n"
        f"distortion_coefficients: {{rows: 1, cols: 4, data: [{fmt(cam.D)}]}}\n"
        f"rectification_matrix: {{rows: 3, cols: 3, data: [{fmt(R)}]}}\n"
        f"projection_matrix: {{rows: 3, cols: 4, data: [{fmt(P)}]}}\n")


def test_kannala_brandt_camera_yaml_pair(tmp_path):
    left, right, (R1, P1), (R2, P2) = _ros_stereo_calibration()
    _yaml_camera(tmp_path / "l.yaml", left, R1, P1, "kannala_brandt")
    _yaml_camera(tmp_path / "r.yaml", right, R2, P2, "kannala_brandt")
    cal = load_calibration([tmp_path / "l.yaml", tmp_path / "r.yaml"], fov_deg=85.0)
    assert cal.distortion_model == "equidistant" and cal.fx_px == pytest.approx(
        (W / 2) / math.tan(math.radians(42.5)))
    _check_stereo_geometry(cal, _points())
    text = (tmp_path / "l.yaml").read_text()
    (tmp_path / "l.yaml").write_text(text.replace("kannala_brandt", "equidistnt"))
    with pytest.raises(CalibrationError, match="'equidistnt'.*did you mean 'equidistant'"):
        load_calibration([tmp_path / "l.yaml", tmp_path / "r.yaml"])
    (tmp_path / "l.yaml").write_text(text.replace("camera_name", "camera_nam"))
    with pytest.raises(CalibrationError, match="unknown key 'camera_nam'.*'camera_name'"):
        load_calibration([tmp_path / "l.yaml", tmp_path / "r.yaml"])


def test_fisheye_needs_four_coefficients_and_rectified_fov_needs_a_fisheye(tmp_path):
    left, right, (R1, P1), (R2, P2) = _ros_stereo_calibration()
    five = _camera_info(left, R1, P1, "equidistant")
    five.d = np.r_[D_L, 0.0]
    with pytest.raises(CalibrationError, match="4 coefficients"):
        from_camera_infos(five, _camera_info(right, R2, P2, "equidistant"), "/l", "/r", False)
    pin = [CameraModel(W, H, K_L, np.zeros(5), np.eye(3), np.hstack([K_L, np.zeros((3, 1))]))
           for _ in range(2)]
    with pytest.raises(CalibrationError, match="--rectified-fov is for fisheye"):
        rectify_pair(*pin, T_RL, "t", fov_deg=80.0)




def test_kalibr_camchain_radtan_euroc(tmp_path):
    f = tmp_path / "camchain.yaml"
    f.write_text(EUROC_CAMCHAIN)
    cal = load_calibration([f])
    # EuRoC's stereo baseline is 110.07 mm (the translation of T_cn_cnm1)
    assert cal.baseline_m == pytest.approx(0.11008, abs=2e-5)
    assert cal.needs_rectification and cal.distortion_model == "plumb_bob"
    assert (cal.width, cal.height) == (752, 480)
    assert kalibr_camchain(f).topics == ("/cam0/image_raw", "/cam1/image_raw")
    with pytest.raises(CalibrationError, match="--rectified-fov is for fisheye"):
        load_calibration([f], fov_deg=80.0)


def test_kalibr_camchain_equidistant_is_rectified_as_fisheye(tmp_path):
    rows = "\n".join(f"  - [{', '.join(f'{v:.12g}' for v in r)}]" for r in T_RL)
    cam = lambda K, D, extra="": (  # noqa: E731
        f"  camera_model: pinhole\n  distortion_model: equidistant\n"
        f"  distortion_coeffs: [{', '.join(map(str, D))}]\n"
        f"  intrinsics: [{K[0, 0]}, {K[1, 1]}, {K[0, 2]}, {K[1, 2]}]\n"
        f"  resolution: [{W}, {H}]\n{extra}")
    f = tmp_path / "camchain.yaml"
    f.write_text("cam0:\n" + cam(K_L, D_L) + "cam1:\n" + cam(K_R, D_R, f"  T_cn_cnm1:\n{rows}\n"))
    cal = load_calibration([f], fov_deg=90.0)
    assert cal.left.fisheye and cal.rectified_fov_deg == 90.0
    _check_stereo_geometry(cal, _points())


@pytest.mark.parametrize("edit, message", [
    (("distortion_coeffs: [-0.28340811", "distortion_coefs: [-0.28340811"),
     "cam0: unknown key 'distortion_coefs'; did you mean 'distortion_coeffs'"),
    (("cam1:", "cam_1:"), "unknown key 'cam_1'; did you mean 'cam1'"),
    (("camera_model: pinhole\n  distortion_coeffs: [-0.28340811",
      "camera_model: omni\n  distortion_coeffs: [-0.28340811"), "'omni' is not supported"),
    (("distortion_model: radtan\n  intrinsics: [458", "distortion_model: fov\n  intrinsics: [458"),
     "'fov' is not supported"),
    (("intrinsics: [458.654, 457.296, 367.215, 248.375]", "intrinsics: [458.654, 457.296]"),
     "intrinsics must be 4 numbers"),
    (("resolution: [752, 480]\n  rostopic: /cam0", "resolution: [752, 400]\n  rostopic: /cam0"),
     "differ in resolution"),
    # a calibrated side beyond what a log image may have (logs.images refuses it) is refused
    # here too, not first in the map it would be taught into
    (("resolution: [752, 480]\n  rostopic: /cam0",
      f"resolution: [{MAX_IMAGE_SIDE + 1}, 480]\n  rostopic: /cam0"),
     f"each at most {MAX_IMAGE_SIDE}"),
    (("  T_cn_cnm1:\n", "  T_cn_cnm1_x:\n"), "unknown key 'T_cn_cnm1_x'; did you mean 'T_cn_cnm1'"),
    (("[0.9999972564779", "[1.9999972564779"), "not a rigid transform"),
    (("-0.1100738612", "-5.1100738612"), "baseline 5.11.* is implausible"),
])
def test_kalibr_camchain_errors_name_the_key_and_fix(tmp_path, edit, message):
    assert EUROC_CAMCHAIN.count(edit[0]) == 1
    f = tmp_path / "camchain.yaml"
    f.write_text(EUROC_CAMCHAIN.replace(*edit))
    with pytest.raises(CalibrationError, match=message):
        load_calibration([f])


def test_kalibr_missing_extrinsic(tmp_path):
    f = tmp_path / "camchain.yaml"
    f.write_text(EUROC_CAMCHAIN.split("  T_cn_cnm1:")[0] + EUROC_CAMCHAIN.split(
        "- [0.0, 0.0, 0.0, 1.0]\n")[1])
    with pytest.raises(CalibrationError, match="T_cn_cnm1 is missing"):
        load_calibration([f])


def _fisheye_log(path, pairs=(("/camera/fisheye1", "/camera/fisheye2"),), info=True):
    """A short log of a fisheye pair written with vtr's LogWriter, CameraInfo as ROS fisheye
    calibration writes it (equidistant, K, D, R, P)."""
    from vtr_cli.logs.writer import LogWriter

    left, right, (R1, P1), (R2, P2) = _ros_stereo_calibration()
    rng = np.random.default_rng(0)
    with LogWriter(path) as out:
        for k in range(3):
            t = 1_000_000_000 + k * 100_000_000
            for ns, cam, R, P in [(a, left, R1, P1) for a, _ in pairs] + [
                    (b, right, R2, P2) for _, b in pairs]:
                out.image(f"{ns}/image_raw", t, "cam", rng.integers(0, 255, (H, W), np.uint8))
                if info:
                    out.camera_info(f"{ns}/camera_info", t, "cam", {
                        "height": H, "width": W, "distortion_model": "equidistant",
                        "d": list(cam.D), "k": list(cam.K.ravel()), "r": list(R.ravel()),
                        "p": list(P.ravel()), "binning_x": 0, "binning_y": 0,
                        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0,
                                "do_rectify": False}})
    return path


def test_vtr_info_on_a_fisheye_log_with_rectified_fov(tmp_path):
    from tests.helpers.cli import vtr

    log = _fisheye_log(tmp_path / "fish.mcap")
    p = vtr("info", log, "--json", "--rectified-fov", 80)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)["stereo"]
    assert s["distortion_model"] == "equidistant" and s["rectify"] and s["pairs"] == 3
    assert s["rectified_fov_deg"] == 80.0
    assert s["fx_px"] == pytest.approx((W / 2) / math.tan(math.radians(40)))
    assert s["baseline_m"] == pytest.approx(np.linalg.norm(T_RL[:3, 3]), rel=1e-6)
    p = vtr("info", log, "--rectified-fov", 179)
    assert p.returncode == 2 and "--rectified-fov" in p.stderr


def test_camchain_rostopics_choose_the_pair(tmp_path):
    from vtr_cli.logs.reader import Log
    from vtr_cli.logs.stereo import StereoOptions, choose_stereo, detect_stereo

    # two pairs: detection alone takes /camera/fisheye1+2 (first by name); the camchain names
    # the other one
    log = _fisheye_log(tmp_path / "two.mcap", info=False, pairs=(
        ("/camera/fisheye1", "/camera/fisheye2"), ("/rig/left", "/rig/right")))
    assert (detect_stereo(Log(log)).left) == "/camera/fisheye1/image_raw"
    rows = "\n".join(f"  - [{', '.join(f'{v:.12g}' for v in r)}]" for r in T_RL)
    cam = lambda K, D, topic, extra="": (  # noqa: E731
        f"  camera_model: pinhole\n  distortion_model: equidistant\n"
        f"  distortion_coeffs: [{', '.join(map(str, D))}]\n"
        f"  intrinsics: [{K[0, 0]}, {K[1, 1]}, {K[0, 2]}, {K[1, 2]}]\n"
        f"  resolution: [{W}, {H}]\n  rostopic: {topic}\n{extra}")
    chain = tmp_path / "camchain.yaml"
    chain.write_text("cam0:\n" + cam(K_L, D_L, "/rig/left/image_raw") + "cam1:\n"
                     + cam(K_R, D_R, "/rig/right/image_raw", f"  T_cn_cnm1:\n{rows}\n"))
    topics, cal = choose_stereo(Log(log), StereoOptions(calib=(chain,)))
    assert (topics.left, topics.right) == ("/rig/left/image_raw", "/rig/right/image_raw")
    assert cal.left.fisheye and cal.rectified_fov_deg == 90.0


def test_kalibr_cameras_facing_opposite_ways_are_no_stereo_pair(tmp_path):
    """Issue 29: a camchain whose cam1 looks backwards (rotated 180 deg about y) was accepted
    as a stereo pair; cameras whose optical axes are 90 deg or more apart see ahead nothing in
    common."""
    f = tmp_path / "camchain.yaml"
    f.write_text(EUROC_CAMCHAIN.replace(
        "[0.9999972564779, 0.0023129076, 0.0003760869, -0.1100738612]",
        "[-1.0, 0.0, 0.0, -0.1100738612]").replace(
        "[-0.0023168009, 0.9999325452, 0.0113820009, 0.0003991557]",
        "[0.0, 1.0, 0.0, 0.0003991557]").replace(
        "[-0.0003497170, -0.0113828436, 0.9999351500, -0.0008537830]",
        "[0.0, 0.0, -1.0, -0.0008537830]"))
    with pytest.raises(CalibrationError, match="optical axes are 180 deg apart"):
        load_calibration([f])
