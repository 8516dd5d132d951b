"""Stereo calibration: from CameraInfo pairs, ROS camera_info YAML pairs, KITTI ``calib.txt``,
EuRoC ``sensor.yaml`` pairs and Kalibr ``camchain.yaml``; rectification of raw images.

The result is always a rectified pinhole pair: left intrinsics (fx, fy, cx, cy in pixels) and the
baseline in metres; for raw images also the maps that rectify them. A baseline that is zero,
negative or implausible is refused with a message naming where it came from and ``--baseline``.

Pinhole cameras (``plumb_bob``, ``rational_polynomial``; Kalibr ``radtan``) are rectified with
OpenCV's pinhole model; fisheye cameras (ROS ``equidistant``, ``kannala_brandt``; Kalibr
``equidistant``) with its fisheye (Kannala-Brandt) model, to a pinhole pair whose horizontal field
of view is ``--rectified-fov`` (default 90 deg, or 90 % of the fisheye's own if that is narrower).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import yaml

from vtr_cli.errors import CalibrationError
from vtr_cli.geometry import T_from
from vtr_cli.model.camera import MAX_IMAGE_SIDE, CameraModel, StereoCalibration
from vtr_cli.store.regular import read_regular_text
from vtr_cli.validation import nearest

_log = logging.getLogger(__name__)

MIN_BASELINE_M = 0.01
MAX_BASELINE_M = 2.0
PINHOLE_MODELS = ("plumb_bob", "rational_polynomial")
FISHEYE_MODELS = ("equidistant", "kannala_brandt", "fisheye")
DEFAULT_RECTIFIED_FOV_DEG = 90.0
MIN_RECTIFIED_FOV_DEG, MAX_RECTIFIED_FOV_DEG = 10.0, 160.0


def check_keys(doc: dict, known, where: str) -> None:
    """A CalibrationError for the first key of ``doc`` that is not ``known``."""
    for key in doc:
        if key not in known:
            raise CalibrationError(f"{where}: unknown key {key!r}; did you mean "
                                   f"{nearest(key, known)!r}?")


def distortion_model(name: str | None, n_coeffs: int, where: str) -> str:
    """The canonical model name (a fisheye one: ``equidistant``), or an error naming the nearest
    supported one; an empty name is ``plumb_bob`` (drivers of undistorted cameras leave it so)."""
    name = (name or "plumb_bob").strip().lower()
    if name in FISHEYE_MODELS:
        if n_coeffs not in (0, 4):
            raise CalibrationError(f"{where}: the {name} (fisheye) model takes 4 coefficients "
                                   f"k1..k4, got {n_coeffs}")
        return "equidistant"
    if name not in PINHOLE_MODELS:
        known = PINHOLE_MODELS + FISHEYE_MODELS
        raise CalibrationError(f"{where}: distortion model {name!r} is not supported (did you "
                               f"mean {nearest(name, known)!r}?); supported: "
                               f"{', '.join(known)}")
    return name


# Plausible focal lengths as a multiple of the image's longer side: below 0.05 a pinhole sees
# more than 170 deg and an equidistant fisheye more than 2 x 10 rad (impossible, r = f theta); above
# 1000 the view is under 0.06 deg, narrower than any telescope a robot carries.
MIN_FOCAL_PER_SIDE, MAX_FOCAL_PER_SIDE = 0.05, 1000.0


def checked_camera(cam: CameraModel, where: str) -> CameraModel:
    """``cam`` if its intrinsics can describe a real camera: finite K, D, R, P; fx, fy (K and a
    given P) positive and within MIN/MAX_FOCAL_PER_SIDE of the image size; the principal point
    inside the image. Else a CalibrationError naming ``where`` (a damaged or crafted file would
    otherwise end in an overflow or a division by zero deep in the rectification)."""
    for name, a in (("camera matrix K", cam.K), ("distortion D", cam.D),
                    ("rectification R", cam.R), ("projection P", cam.P)):
        if not np.all(np.isfinite(a)):
            raise CalibrationError(f"{where}: the {name} has values that are not finite")
    side = max(cam.width, cam.height)
    for name, M in (("K", cam.K), ("P", cam.P)):
        if name == "P" and not np.any(M):
            continue
        fx, fy, cx, cy = float(M[0, 0]), float(M[1, 1]), float(M[0, 2]), float(M[1, 2])
        if fx <= 0 or fy <= 0 or (side > 0 and not all(
                MIN_FOCAL_PER_SIDE * side <= f <= MAX_FOCAL_PER_SIDE * side for f in (fx, fy))):
            raise CalibrationError(
                f"{where}: {name} focal lengths fx {fx:g}, fy {fy:g} px are not a real camera's"
                + (f" for a {cam.width}x{cam.height} image (plausible: "
                   f"{MIN_FOCAL_PER_SIDE * side:g} to {MAX_FOCAL_PER_SIDE * side:g} px)"
                   if side > 0 else " (they must be > 0)"))
        if cam.width > 0 and cam.height > 0 and not (0 <= cx <= cam.width
                                                     and 0 <= cy <= cam.height):
            raise CalibrationError(f"{where}: {name} principal point ({cx:g}, {cy:g}) px lies "
                                   f"outside the {cam.width}x{cam.height} image")
    return cam


def check_baseline_value(baseline_m: float, where: str) -> float:
    """A plausible stereo baseline (m), or a CalibrationError naming ``where`` and the fix."""
    if not math.isfinite(baseline_m) or baseline_m <= 0.0:
        raise CalibrationError(
            f"{where}: stereo baseline is {'zero' if baseline_m == 0 else 'negative or invalid'} "
            f"({baseline_m:g} m); give the real one with --baseline M")
    if not MIN_BASELINE_M <= baseline_m <= MAX_BASELINE_M:
        raise CalibrationError(
            f"{where}: stereo baseline {baseline_m:g} m is implausible (expected "
            f"{MIN_BASELINE_M}-{MAX_BASELINE_M} m); give the real one with --baseline M")
    return baseline_m


def check_projections(P_left: np.ndarray, P_right: np.ndarray, where: str,
                      names: tuple[str, str] = ("the left P", "the right P")) -> None:
    """A CalibrationError naming ``where`` unless the two 3x4 projection matrices of a
    rectified pair (``names``: how the file calls them) are a real camera's: finite, focal
    lengths fx and fy positive, and the right's fx, fy and cy the left's (one rectification
    makes both: a right P that differs comes from a damaged file or another rig). The
    principal point's x may differ (``StereoCalibration.cx_right_px``)."""
    for name, P in zip(names, (P_left, P_right), strict=True):
        if not np.all(np.isfinite(P)):
            raise CalibrationError(f"{where}: {name} has values that are not finite")
        if not (P[0, 0] > 0 and P[1, 1] > 0):
            raise CalibrationError(f"{where}: {name} has focal lengths fx {P[0, 0]:g}, fy "
                                   f"{P[1, 1]:g} px; a camera's are positive")
    idx = ((0, 0), (1, 1), (1, 2))
    left, right = (np.array([P[i] for i in idx]) for P in (P_left, P_right))
    if not np.allclose(right, left, rtol=1e-6, atol=1e-6):
        raise CalibrationError(
            f"{where}: {names[1]}'s fx, fy, cy ({', '.join(f'{v:g}' for v in right)}) differ "
            f"from {names[0]}'s ({', '.join(f'{v:g}' for v in left)}); a rectified pair shares "
            "them (a damaged calibration, or one of another rig)")


def from_projections(P_left: np.ndarray, P_right: np.ndarray, width: int, height: int,
                     source: str, left: CameraModel | None = None,
                     right: CameraModel | None = None,
                     baseline_m: float | None = None) -> StereoCalibration:
    """A rectified pair from its two 3x4 projection matrices (right: P[0,3] = -fx * baseline),
    checked (``check_projections``); the right principal point's x is kept as
    ``cx_right_px``.

    ``baseline_m`` (``--baseline``) replaces the baseline the matrices give.
    """
    check_projections(P_left, P_right, source)
    fx = float(P_left[0, 0])
    if baseline_m is None:
        baseline = check_baseline_value(
            -(float(P_right[0, 3]) - float(P_left[0, 3])) / float(P_right[0, 0]), source)
    else:
        baseline = check_baseline_value(baseline_m, "--baseline")
    return StereoCalibration(width, height, fx, float(P_left[1, 1]), float(P_left[0, 2]),
                             float(P_left[1, 2]), baseline, source, left, right,
                             cx_right_px=float(P_right[0, 2]),
                             baseline_source=None if baseline_m is None else "--baseline")


def from_camera_infos(left_msg, right_msg, left_topic: str, right_topic: str,
                      rectified_topics: bool, baseline_m: float | None = None,
                      fov_deg: float | None = None) -> StereoCalibration:
    """From decoded sensor_msgs/CameraInfo messages of the two cameras.

    ``rectified_topics``: the images are already rectified (``image_rect*`` topics), so only P is
    used; otherwise the images are rectified with K, D, R, P when D or R ask for it (fisheye
    cameras always, at ``fov_deg``).
    """
    cams = []
    for msg, topic in ((left_msg, left_topic), (right_msg, right_topic)):
        P = np.asarray(msg.p, dtype=float).reshape(3, 4)
        if not np.any(P):
            raise CalibrationError(f"{topic}: CameraInfo has no projection matrix P; "
                                   "give a calibration with --calib FILE")
        D = np.asarray(msg.d, dtype=float)
        cams.append(checked_camera(CameraModel(
            int(msg.width), int(msg.height), np.asarray(msg.k, dtype=float).reshape(3, 3), D,
            np.asarray(msg.r, dtype=float).reshape(3, 3) if np.any(msg.r) else np.eye(3), P,
            distortion_model(msg.distortion_model, D.size, f"{topic}: CameraInfo")),
            f"{topic}: CameraInfo"))
    return stereo_from_models(cams[0], cams[1], f"{left_topic}, {right_topic}", right_topic,
                              rectified_topics, baseline_m, fov_deg)


def stereo_from_models(left: CameraModel, right: CameraModel, pair: str, source: str,
                       rectified_images: bool, baseline_m: float | None,
                       fov_deg: float | None) -> StereoCalibration:
    """A pair whose K, D, R, P come from CameraInfo or camera_info YAML (``pair`` names both)."""
    if (left.width, left.height) != (right.width, right.height):
        raise CalibrationError(f"{pair}: left and right CameraInfo differ in "
                               f"size ({left.width}x{left.height} vs {right.width}x{right.height})")
    if rectified_images or not (left.fisheye or right.fisheye):
        _pinhole_fov(fov_deg, source, "rectified" if rectified_images else left.distortion_model)
        raw = (None, None) if rectified_images else (left, right)
        return from_projections(left.P, right.P, left.width, left.height, source, *raw,
                                baseline_m=baseline_m)
    # a fisheye pair: its relative pose from the rectifying rotations R and the baseline in P
    # (right P[0,3] = -fx * baseline), then rectified again at the field of view asked for
    t_rect = np.array([(right.P[0, 3] - left.P[0, 3]) / right.P[0, 0],
                       (right.P[1, 3] - left.P[1, 3]) / right.P[1, 1], 0.0])  # X_r - X_l
    if not np.any(t_rect):
        raise CalibrationError(f"{source}: fisheye CameraInfo without the stereo extrinsic (the "
                               "right P has no baseline); give --calib camchain.yaml (Kalibr)")
    return rectify_pair(left, right, T_from(right.R.T @ left.R, right.R.T @ t_rect), source,
                        baseline_m, fov_deg)


def _pinhole_fov(fov_deg: float | None, source: str, kind: str) -> None:
    if fov_deg is not None:
        raise CalibrationError(f"--rectified-fov is for fisheye cameras; {source} describes a "
                               f"{kind} pair (leave the option out)")


MAX_CALIBRATION_BYTES = 1 << 20  # a calibration file (YAML or text) far larger is not one


def read_calibration_text(path: Path) -> str:
    """The text of a calibration file (``--calib``, a dataset's sensor.yaml or calib.txt): a
    regular file of at most :data:`MAX_CALIBRATION_BYTES` (a FIFO would block forever)."""
    return read_regular_text(path, "calibration file", MAX_CALIBRATION_BYTES,
                             CalibrationError, missing="no such calibration file; check the path")


def _yaml(path: Path) -> dict:
    text = read_calibration_text(path)
    if text.startswith("%YAML:"):  # OpenCV-style header (EuRoC), not valid YAML 1.1
        text = text.split("\n", 1)[1]
    try:
        doc = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError) as exc:  # RecursionError: nested past the parser
        raise CalibrationError(f"{path}: not valid YAML ({exc.__class__.__name__})") from None
    if not isinstance(doc, dict):
        raise CalibrationError(f"{path}: not a calibration file")
    return doc


def _matrix(doc: dict, key: str, shape: tuple[int, ...], path: Path | str) -> np.ndarray:
    node = doc.get(key)
    data = node.get("data") if isinstance(node, dict) else node
    try:
        out = np.asarray(data, dtype=float).reshape(shape)
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: {key} missing or not {shape}") from None
    if not np.all(np.isfinite(out)):
        raise CalibrationError(f"{path}: {key} has values that are not finite")
    return out


ROS_YAML_KEYS = ("image_width", "image_height", "camera_name", "camera_matrix",
                 "distortion_model", "distortion_coefficients", "rectification_matrix",
                 "projection_matrix")


def _ros_yaml_camera(path: Path) -> CameraModel:
    doc = _yaml(path)
    check_keys(doc, ROS_YAML_KEYS, f"{path} (ROS camera_info YAML)")
    D = _matrix(doc, "distortion_coefficients", (-1,), path) \
        if "distortion_coefficients" in doc else np.zeros(0)
    try:
        w, h = int(doc.get("image_width", 0)), int(doc.get("image_height", 0))
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: image_width and image_height must be integers") from None
    return checked_camera(CameraModel(
        w, h, _matrix(doc, "camera_matrix", (3, 3), path), D,
        _matrix(doc, "rectification_matrix", (3, 3), path)
        if "rectification_matrix" in doc else np.eye(3),
        _matrix(doc, "projection_matrix", (3, 4), path),
        distortion_model(doc.get("distortion_model"), D.size, str(path))), str(path))


EUROC_MODELS = {"radial-tangential": "plumb_bob", "equidistant": "equidistant"}


def euroc_camera(path: Path) -> tuple[CameraModel, np.ndarray]:
    """One camera of an EuRoC ``sensor.yaml`` and its ``T_BS`` (camera pose in the body frame)."""
    doc = _yaml(path)
    try:
        fu, fv, cu, cv = (float(v) for v in doc["intrinsics"])
        w, h = (int(v) for v in doc["resolution"])
        D = np.asarray(doc["distortion_coefficients"], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise CalibrationError(f"{path}: not an EuRoC sensor.yaml (intrinsics, resolution, "
                               "distortion_coefficients)") from None
    name = doc.get("distortion_model", "radial-tangential")
    if name not in EUROC_MODELS:
        raise CalibrationError(f"{path}: distortion model {name!r} is not supported (did you "
                               f"mean {nearest(name, EUROC_MODELS)!r}?)")
    K = np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1.0]])
    T_BS = _matrix(doc, "T_BS", (4, 4), path)
    return checked_camera(CameraModel(w, h, K, D, np.eye(3), np.hstack([K, np.zeros((3, 1))]),
                                      distortion_model(EUROC_MODELS[name], D.size, str(path))),
                          str(path)), T_BS


KALIBR_CAMERA_KEYS = ("camera_model", "intrinsics", "distortion_model", "distortion_coeffs",
                      "resolution", "rostopic", "T_cn_cnm1", "T_cam_imu", "cam_overlaps",
                      "timeshift_cam_imu")
KALIBR_CAMERA_MODELS = ("pinhole", "omni", "eucm", "ds")
KALIBR_DISTORTION = {"radtan": ("plumb_bob", 4), "equidistant": ("equidistant", 4),
                     "none": ("plumb_bob", 0)}


@dataclass(frozen=True)
class Camchain:
    """The first two cameras of a Kalibr ``camchain.yaml`` and the pose of cam1 from cam0."""

    left: CameraModel
    right: CameraModel
    T_right_left: np.ndarray
    topics: tuple[str | None, str | None]


def _kalibr_numbers(cam: dict, key: str, n: int | None, where: str) -> np.ndarray:
    value = cam.get(key)
    ok = isinstance(value, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    out = np.asarray(value, dtype=float) if ok else np.zeros(0)
    if not ok or (n is not None and out.size != n) or not np.all(np.isfinite(out)):
        size = f"{n} numbers" if n is not None else "a list of numbers"
        raise CalibrationError(f"{where}: {key} must be {size}, got {value!r}")
    return out


def _kalibr_camera(cam, name: str, path: Path) -> tuple[CameraModel, str | None]:
    where = f"{path}: {name}"
    if not isinstance(cam, dict):
        raise CalibrationError(f"{where}: must be a mapping of camera_model, intrinsics, ...")
    check_keys(cam, KALIBR_CAMERA_KEYS, where)
    for key in ("camera_model", "intrinsics", "distortion_model", "distortion_coeffs",
                "resolution"):
        if key not in cam:
            raise CalibrationError(f"{where}: {key} is missing (Kalibr camchain.yaml)")
    model = cam["camera_model"]
    if model != "pinhole":
        hint = "is not supported" if model in KALIBR_CAMERA_MODELS else \
            f"is unknown (did you mean {nearest(model, KALIBR_CAMERA_MODELS)!r}?)"
        raise CalibrationError(f"{where}: camera_model {model!r} {hint}; vtr reads pinhole "
                               "cameras with radtan or equidistant distortion")
    dist = cam["distortion_model"]
    if dist not in KALIBR_DISTORTION:
        raise CalibrationError(f"{where}: distortion_model {dist!r} is not supported (did you "
                               f"mean {nearest(dist, KALIBR_DISTORTION)!r}?); use radtan "
                               "or equidistant")
    canonical, n_coeffs = KALIBR_DISTORTION[dist]
    fu, fv, cu, cv = _kalibr_numbers(cam, "intrinsics", 4, where)
    if fu <= 0 or fv <= 0:
        raise CalibrationError(f"{where}: intrinsics [fu, fv, cu, cv] need fu, fv > 0")
    D = _kalibr_numbers(cam, "distortion_coeffs", n_coeffs, where)
    res = _kalibr_numbers(cam, "resolution", 2, where)
    if np.any(res < 1) or np.any(res > MAX_IMAGE_SIDE) or np.any(res != np.round(res)):
        raise CalibrationError(f"{where}: resolution must be [width, height] in pixels, "
                               f"each at most {MAX_IMAGE_SIDE}, got {cam['resolution']!r}")
    topic = cam.get("rostopic")
    if topic is not None and not (isinstance(topic, str) and topic):
        raise CalibrationError(f"{where}: rostopic must be a topic name, got {topic!r}")
    K = np.array([[fu, 0.0, cu], [0.0, fv, cv], [0.0, 0.0, 1.0]])
    return checked_camera(CameraModel(int(res[0]), int(res[1]), K, D, np.eye(3),
                                      np.hstack([K, np.zeros((3, 1))]), canonical), where), topic


def kalibr_camchain(path: Path, doc: dict | None = None) -> Camchain:
    """cam0 (left) and cam1 (right) of a Kalibr ``camchain.yaml``, every key checked."""
    doc = _yaml(path) if doc is None else doc
    cams = sorted(k for k in doc if isinstance(k, str) and k[:3] == "cam" and k[3:].isdigit())
    for key in doc:
        if key not in cams:
            raise CalibrationError(f"{path}: unknown key {key!r}; did you mean "
                                   f"{nearest(key, ('cam0', 'cam1'))!r}? (a Kalibr "
                                   "camchain.yaml holds cam0, cam1, ...)")
    if "cam0" not in doc or "cam1" not in doc:
        raise CalibrationError(f"{path}: a stereo camchain needs cam0 and cam1")
    if len(cams) > 2:
        _log.info("%s: using cam0 and cam1 of %d cameras", path, len(cams))
    (left, lt), (right, rt) = (_kalibr_camera(doc[c], c, path) for c in ("cam0", "cam1"))
    if (left.width, left.height) != (right.width, right.height):
        raise CalibrationError(f"{path}: cam0 and cam1 differ in resolution "
                               f"({left.width}x{left.height} vs {right.width}x{right.height})")
    if "T_cn_cnm1" not in doc["cam1"]:
        raise CalibrationError(f"{path}: cam1: T_cn_cnm1 is missing (the pose of cam1 from "
                               "cam0)")
    T = _matrix(doc["cam1"], "T_cn_cnm1", (4, 4), f"{path}: cam1")
    R = T[:3, :3]
    if not (np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(R @ R.T, np.eye(3), atol=1e-4)
            and np.linalg.det(R) > 0):
        raise CalibrationError(f"{path}: cam1: T_cn_cnm1 is not a rigid transform (rotation "
                               "and translation, last row 0 0 0 1)")
    return Camchain(left, right, T, (lt, rt))


def camchain_topics(files) -> tuple[str | None, str | None] | None:
    """The image topics a single Kalibr camchain ``--calib`` names (None: not a camchain)."""
    if len(files) != 1 or Path(files[0]).suffix == ".txt":
        return None
    doc = _yaml(Path(files[0]))
    return kalibr_camchain(Path(files[0]), doc).topics if "cam0" in doc else None


def _kitti(path: Path, baseline_m: float | None) -> StereoCalibration:
    try:
        lines = [ln.split(":", 1)[-1].split() for ln in read_calibration_text(path).splitlines()
                 if ln.strip()]
        Ps = [np.asarray(v, dtype=float).reshape(3, 4) for v in lines if len(v) == 12]
    except (OSError, ValueError, UnicodeDecodeError):
        raise CalibrationError(f"{path}: not a KITTI calib.txt (3x4 projection matrices)") from None
    if len(Ps) < 2:
        raise CalibrationError(f"{path}: needs two 3x4 projection matrices (left, right)")
    return from_projections(Ps[0], Ps[1], 0, 0, str(path), baseline_m=baseline_m)


def load_calibration(files: list[Path], width: int = 0, height: int = 0,
                     baseline_m: float | None = None,
                     fov_deg: float | None = None) -> StereoCalibration:
    """``--calib``: one KITTI ``calib.txt`` or Kalibr ``camchain.yaml``, or a left/right pair of
    ROS camera_info or EuRoC ``sensor.yaml`` files. ``width``/``height`` fill in what KITTI files
    do not say; ``fov_deg``: a fisheye pair's rectified field of view."""
    files = [Path(f) for f in files]
    if len(files) == 1 and files[0].suffix == ".txt":
        _pinhole_fov(fov_deg, str(files[0]), "rectified (KITTI)")
        cal = _kitti(files[0], baseline_m)
        return replace(cal, width=width or cal.width, height=height or cal.height)
    if len(files) == 1:
        doc = _yaml(files[0])
        if "cam0" not in doc:
            raise CalibrationError(f"{files[0]}: not a Kalibr camchain.yaml (no cam0); one "
                                   "--calib file is a KITTI calib.txt or a camchain.yaml, else "
                                   "give two files (left, right)")
        chain = kalibr_camchain(files[0], doc)
        return rectify_pair(chain.left, chain.right, chain.T_right_left, str(files[0]),
                            baseline_m, fov_deg)
    if len(files) != 2:
        raise CalibrationError("--calib: give one KITTI calib.txt or Kalibr camchain.yaml, or "
                               "two files (left, right)")
    first = _yaml(files[0])
    if "T_BS" in first:
        (left, T_BS_l), (right, T_BS_r) = euroc_camera(files[0]), euroc_camera(files[1])
        return rectify_pair(left, right, np.linalg.inv(T_BS_r) @ T_BS_l, f"{files[1]}",
                            baseline_m, fov_deg)
    left, right = _ros_yaml_camera(files[0]), _ros_yaml_camera(files[1])
    return stereo_from_models(left, right, f"{files[0]}, {files[1]}", str(files[1]), False,
                              baseline_m, fov_deg)


MAX_AXES_DEG = 90.0  # two cameras of a stereo pair: their optical axes less far apart


def rectify_pair(left: CameraModel, right: CameraModel, T_right_left: np.ndarray,
                 source: str, baseline_m: float | None = None,
                 fov_deg: float | None = None) -> StereoCalibration:
    """Rectification of two raw cameras from their relative pose (``X_r = T X_l``): OpenCV's
    pinhole model, or for a fisheye pair its fisheye model at ``fov_deg``."""
    if left.fisheye != right.fisheye:
        raise CalibrationError(f"{source}: one camera is fisheye ({left.distortion_model} / "
                               f"{right.distortion_model}); both must use the same model")
    size = (left.width, left.height)
    R = T_right_left[:3, :3].copy()
    t = T_right_left[:3, 3].reshape(3, 1).copy()
    # the angle between the optical axes (z): rectification turns each camera by half of it,
    # and past 90 deg apart two cameras see ahead nothing in common (opposite-facing cameras
    # were accepted as a pair)
    axes_deg = math.degrees(math.acos(float(np.clip(R[2, 2], -1.0, 1.0))))
    if axes_deg >= MAX_AXES_DEG:
        raise CalibrationError(f"{source}: the cameras' optical axes are {axes_deg:.0f} deg "
                               f"apart (at most {MAX_AXES_DEG:g}); a stereo pair looks the same "
                               "way: give the calibration of a forward-looking pair")
    if not left.fisheye:
        _pinhole_fov(fov_deg, source, left.distortion_model)
        R1, R2, P1, P2, *_ = cv2.stereoRectify(left.K, left.D, right.K, right.D, size, R, t,
                                               flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
        return from_projections(P1, P2, left.width, left.height, source,
                                replace(left, R=R1, P=P1), replace(right, R=R2, P=P2),
                                baseline_m)
    left, right = (replace(c, D=_fisheye_d(c)) for c in (left, right))
    fov_deg = _fisheye_fov(left, right, fov_deg, source)
    R1, R2, _, P2, _ = cv2.fisheye.stereoRectify(left.K, left.D, right.K, right.D, size, R, t,
                                                 flags=cv2.CALIB_ZERO_DISPARITY)
    # the rotations are the fisheye rectification's; the focal length is the one asked for
    f = (left.width / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    P1 = np.array([[f, 0.0, (left.width - 1) / 2.0, 0.0], [0.0, f, (left.height - 1) / 2.0, 0.0],
                   [0.0, 0.0, 1.0, 0.0]])
    P2n = P1.copy()
    P2n[:2, 3] = P2[:2, 3] / P2[0, 0] * f  # -f * baseline along the rectified x axis
    cal = from_projections(P1, P2n, left.width, left.height, source, replace(left, R=R1, P=P1),
                           replace(right, R=R2, P=P2n), baseline_m)
    return replace(cal, rectified_fov_deg=fov_deg)


def _fisheye_d(cam: CameraModel) -> np.ndarray:
    return cam.D.reshape(4, 1).astype(float) if cam.D.size else np.zeros((4, 1))


def _fisheye_fov(left: CameraModel, right: CameraModel, fov_deg: float | None,
                 source: str) -> float:
    """The rectified field of view: asked for (checked), else the default."""
    seen = min(left.horizontal_fov_deg(), right.horizontal_fov_deg())
    if fov_deg is None:
        return round(min(DEFAULT_RECTIFIED_FOV_DEG, 0.9 * seen), 1)
    if not MIN_RECTIFIED_FOV_DEG <= fov_deg <= MAX_RECTIFIED_FOV_DEG:
        raise CalibrationError(f"--rectified-fov {fov_deg:g}: give {MIN_RECTIFIED_FOV_DEG:g}-"
                               f"{MAX_RECTIFIED_FOV_DEG:g} deg")
    if fov_deg > seen:
        raise CalibrationError(f"--rectified-fov {fov_deg:g}: wider than the fisheye cameras of "
                               f"{source} see across their middle row ({seen:.0f} deg); choose "
                               "less")
    return float(fov_deg)


class Rectifier:
    """Remaps raw left/right images to the rectified pair of a calibration (identity if none)."""

    def __init__(self, cal: StereoCalibration):
        self._maps = None
        if cal.needs_rectification:
            size = (cal.width, cal.height)
            self._maps = [
                (cv2.fisheye.initUndistortRectifyMap if c.fisheye else
                 cv2.initUndistortRectifyMap)(c.K, c.D, c.R, c.P[:3, :3], size, cv2.CV_16SC2)
                for c in (cal.left, cal.right)
            ]

    def __call__(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._maps is None:
            return left, right
        return tuple(cv2.remap(img, m1, m2, cv2.INTER_LINEAR)
                     for img, (m1, m2) in zip((left, right), self._maps, strict=True))
