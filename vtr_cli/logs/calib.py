"""Stereo calibration: from CameraInfo pairs, ROS camera_info YAML pairs, KITTI ``calib.txt`` and
EuRoC ``sensor.yaml`` pairs; rectification of raw images.

The result is always a rectified pinhole pair: left intrinsics (fx, fy, cx, cy in pixels) and the
baseline in metres; for raw images also the maps that rectify them. A baseline that is zero,
negative or implausible is refused with a message naming where it came from and ``--baseline``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import yaml

from vtr_cli.errors import CalibrationError

MIN_BASELINE_M = 0.01
MAX_BASELINE_M = 2.0


@dataclass(frozen=True)
class CameraModel:
    """One camera as calibrated: intrinsics K, distortion D, rectifying rotation R, projection P."""

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    R: np.ndarray
    P: np.ndarray
    distortion_model: str = "plumb_bob"

    @property
    def is_rectified(self) -> bool:
        """True when the images need no remapping (no distortion, identity R)."""
        return not np.any(self.D) and np.allclose(self.R, np.eye(3))


@dataclass(frozen=True)
class StereoCalibration:
    """A rectified stereo pair (left camera intrinsics and baseline), and how to get there."""

    width: int
    height: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    source: str
    left: CameraModel | None = None
    right: CameraModel | None = None

    @property
    def needs_rectification(self) -> bool:
        return self.left is not None and not (self.left.is_rectified and self.right.is_rectified)

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "fx_px": self.fx_px,
                "fy_px": self.fy_px, "cx_px": self.cx_px, "cy_px": self.cy_px,
                "baseline_m": self.baseline_m, "source": self.source,
                "rectify": self.needs_rectification}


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


def from_projections(P_left: np.ndarray, P_right: np.ndarray, width: int, height: int,
                     source: str, left: CameraModel | None = None,
                     right: CameraModel | None = None,
                     baseline_m: float | None = None) -> StereoCalibration:
    """A rectified pair from its two 3x4 projection matrices (right: P[0,3] = -fx * baseline).

    ``baseline_m`` (``--baseline``) replaces the baseline the matrices give.
    """
    fx = float(P_left[0, 0])
    if fx <= 0 or P_right[0, 0] <= 0:
        raise CalibrationError(f"{source}: projection matrix has no focal length (P[0,0] = {fx})")
    if baseline_m is None:
        baseline = check_baseline_value(
            -(float(P_right[0, 3]) - float(P_left[0, 3])) / float(P_right[0, 0]), source)
    else:
        baseline = check_baseline_value(baseline_m, "--baseline")
    return StereoCalibration(width, height, fx, float(P_left[1, 1]), float(P_left[0, 2]),
                             float(P_left[1, 2]), baseline, source, left, right)


def from_camera_infos(left_msg, right_msg, left_topic: str, right_topic: str,
                      rectified_topics: bool, baseline_m: float | None = None
                      ) -> StereoCalibration:
    """From decoded sensor_msgs/CameraInfo messages of the two cameras.

    ``rectified_topics``: the images are already rectified (``image_rect*`` topics), so only P is
    used; otherwise the images are rectified with K, D, R, P when D or R ask for it.
    """
    cams = []
    for msg, topic in ((left_msg, left_topic), (right_msg, right_topic)):
        P = np.asarray(msg.p, dtype=float).reshape(3, 4)
        if not np.any(P):
            raise CalibrationError(f"{topic}: CameraInfo has no projection matrix P; "
                                   "give a calibration with --calib FILE")
        cams.append(CameraModel(int(msg.width), int(msg.height),
                                np.asarray(msg.k, dtype=float).reshape(3, 3),
                                np.asarray(msg.d, dtype=float),
                                np.asarray(msg.r, dtype=float).reshape(3, 3)
                                if np.any(msg.r) else np.eye(3), P,
                                msg.distortion_model or "plumb_bob"))
    left, right = cams
    if (left.width, left.height) != (right.width, right.height):
        raise CalibrationError(f"{left_topic}, {right_topic}: left and right CameraInfo differ in "
                               f"size ({left.width}x{left.height} vs {right.width}x{right.height})")
    raw = None if rectified_topics else (left, right)
    return from_projections(left.P, right.P, left.width, left.height, right_topic,
                            *(raw or (None, None)), baseline_m=baseline_m)


def _yaml(path: Path) -> dict:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read calibration ({exc.strerror})") from None
    if text.startswith("%YAML:"):  # OpenCV-style header (EuRoC), not valid YAML 1.1
        text = text.split("\n", 1)[1]
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: not valid YAML ({exc.__class__.__name__})") from None
    if not isinstance(doc, dict):
        raise CalibrationError(f"{path}: not a calibration file")
    return doc


def _matrix(doc: dict, key: str, shape: tuple[int, ...], path: Path) -> np.ndarray:
    node = doc.get(key)
    data = node.get("data") if isinstance(node, dict) else node
    try:
        return np.asarray(data, dtype=float).reshape(shape)
    except (TypeError, ValueError):
        raise CalibrationError(f"{path}: {key} missing or not {shape}") from None


def _ros_yaml_camera(path: Path) -> CameraModel:
    doc = _yaml(path)
    d = doc.get("distortion_coefficients", {})
    D = np.asarray(d.get("data", []) if isinstance(d, dict) else d, dtype=float)
    return CameraModel(int(doc.get("image_width", 0)), int(doc.get("image_height", 0)),
                       _matrix(doc, "camera_matrix", (3, 3), path), D,
                       _matrix(doc, "rectification_matrix", (3, 3), path)
                       if "rectification_matrix" in doc else np.eye(3),
                       _matrix(doc, "projection_matrix", (3, 4), path),
                       str(doc.get("distortion_model", "plumb_bob")))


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
    if doc.get("distortion_model", "radial-tangential") != "radial-tangential":
        raise CalibrationError(f"{path}: distortion model {doc.get('distortion_model')!r} is not "
                               "supported (radial-tangential only)")
    K = np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1.0]])
    T_BS = _matrix(doc, "T_BS", (4, 4), path)
    return CameraModel(w, h, K, D, np.eye(3), np.hstack([K, np.zeros((3, 1))]),
                       "plumb_bob"), T_BS


def _kitti(path: Path, baseline_m: float | None) -> StereoCalibration:
    try:
        lines = [ln.split(":", 1)[-1].split() for ln in Path(path).read_text().splitlines()
                 if ln.strip()]
        Ps = [np.asarray(v, dtype=float).reshape(3, 4) for v in lines if len(v) == 12]
    except (OSError, ValueError):
        raise CalibrationError(f"{path}: not a KITTI calib.txt (3x4 projection matrices)") from None
    if len(Ps) < 2:
        raise CalibrationError(f"{path}: needs two 3x4 projection matrices (left, right)")
    return from_projections(Ps[0], Ps[1], 0, 0, str(path), baseline_m=baseline_m)


def load_calibration(files: list[Path], width: int = 0, height: int = 0,
                     baseline_m: float | None = None) -> StereoCalibration:
    """``--calib``: one KITTI ``calib.txt``, or a left/right pair of ROS camera_info or EuRoC
    ``sensor.yaml`` files. ``width``/``height`` fill in what KITTI files do not say."""
    files = [Path(f) for f in files]
    if len(files) == 1 and files[0].suffix == ".txt":
        cal = _kitti(files[0], baseline_m)
        return replace(cal, width=width or cal.width, height=height or cal.height)
    if len(files) != 2:
        raise CalibrationError("--calib: give one KITTI calib.txt or two files (left, right)")
    first = _yaml(files[0])
    if "T_BS" in first:
        (left, T_BS_l), (right, T_BS_r) = euroc_camera(files[0]), euroc_camera(files[1])
        return rectify_pair(left, right, np.linalg.inv(T_BS_r) @ T_BS_l, f"{files[1]}",
                            baseline_m)
    left, right = _ros_yaml_camera(files[0]), _ros_yaml_camera(files[1])
    return from_projections(left.P, right.P, left.width, left.height, str(files[1]),
                            left, right, baseline_m)


def rectify_pair(left: CameraModel, right: CameraModel, T_right_left: np.ndarray,
                 source: str, baseline_m: float | None = None) -> StereoCalibration:
    """Rectification of two raw pinhole cameras from their relative pose (``X_r = T X_l``)."""
    size = (left.width, left.height)
    R1, R2, P1, P2, *_ = cv2.stereoRectify(
        left.K, left.D, right.K, right.D, size, T_right_left[:3, :3].copy(),
        T_right_left[:3, 3].reshape(3, 1).copy(),
        flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    return from_projections(P1, P2, left.width, left.height, source,
                            replace(left, R=R1, P=P1), replace(right, R=R2, P=P2), baseline_m)


class Rectifier:
    """Remaps raw left/right images to the rectified pair of a calibration (identity if none)."""

    def __init__(self, cal: StereoCalibration):
        self._maps = None
        if cal.needs_rectification:
            self._maps = [
                cv2.initUndistortRectifyMap(c.K, c.D, c.R, c.P[:3, :3], (cal.width, cal.height),
                                            cv2.CV_16SC2)
                for c in (cal.left, cal.right)
            ]

    def __call__(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._maps is None:
            return left, right
        return tuple(cv2.remap(img, m1, m2, cv2.INTER_LINEAR)
                     for img, (m1, m2) in zip((left, right), self._maps, strict=True))
