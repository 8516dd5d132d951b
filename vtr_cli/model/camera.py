"""The stereo camera as vision sees it: one camera's calibration (K, D, R, P), a rectified pair,
and what a disparity offset does to a triangulated point.

The readers (``vtr_cli.logs.calib``) build these from files; vision, the store and the
simulator use them without reading any file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MIN_DISPARITY_PX = 1.0  # the smallest disparity stereo matching triangulates (vision.features)
# the stereo disparity offset the VO estimates (vision.vo) is kept within the smallest disparity
# triangulated: an offset that large is not a calibration residual but a wrong calibration
MAX_OFFSET_PX = MIN_DISPARITY_PX
# the largest side of an image vtr reads (vtr_cli.logs.images refuses a larger one before it is
# decoded), and so of a map's calibrated images: they came from a log, or from the simulator
MAX_IMAGE_SIDE = 16384


@dataclass(frozen=True)
class CameraModel:
    """One camera as calibrated: intrinsics K, distortion D, rectifying rotation R, projection P."""

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    R: np.ndarray
    P: np.ndarray
    distortion_model: str = "plumb_bob"  # canonical: plumb_bob, rational_polynomial, equidistant

    @property
    def fisheye(self) -> bool:
        return self.distortion_model == "equidistant"

    @property
    def is_rectified(self) -> bool:
        """True when the images need no remapping (pinhole, no distortion, identity R)."""
        return not self.fisheye and not np.any(self.D) and np.allclose(self.R, np.eye(3))

    def horizontal_fov_deg(self) -> float:
        """The field of view (deg) across the image's middle row (fisheye: up to 180 deg)."""
        import cv2  # OpenCV loads only where a field of view is asked for

        pts = np.array([[[0.0, self.K[1, 2]], [self.width - 1.0, self.K[1, 2]]]])
        if self.fisheye:
            und = cv2.fisheye.undistortPoints(pts, self.K, self.D)
        else:
            und = cv2.undistortPoints(pts, self.K, self.D)
        x = np.abs(und.reshape(-1, 2)[:, 0])
        half = np.where(np.isfinite(x), np.arctan(x), math.pi / 2)
        return float(np.degrees(half.sum()))


@dataclass(frozen=True)
class StereoCalibration:
    """A rectified stereo pair (left camera intrinsics and baseline), and how to get there.

    ``cx_right_px``: the rectified right camera's principal point x (px; None: the left's,
    ``cx_px``). A rectification without OpenCV's CALIB_ZERO_DISPARITY (cv2.stereoRectify's
    default is with it), or a ROS CameraInfo pair whose right P says so, gives the two cameras
    different ones: a point at depth z is then seen at disparity fx * baseline / z +
    ``disparity_shift_px``, which triangulation takes off before it makes depth."""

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
    rectified_fov_deg: float | None = None  # fisheye pairs: the rectified horizontal view
    cx_right_px: float | None = None
    # where baseline_m came from when not from ``source`` (``--baseline``); None: ``source``
    baseline_source: str | None = None

    def __post_init__(self) -> None:
        if self.cx_right_px is None:
            object.__setattr__(self, "cx_right_px", self.cx_px)

    @property
    def disparity_shift_px(self) -> float:
        """What the principal points add to every measured disparity (px): cx - cx_right (a
        right camera at x = -baseline sees a point at u_r = fx (x - b) / z + cx_right)."""
        return float(self.cx_px - self.cx_right_px)

    @property
    def needs_rectification(self) -> bool:
        return self.left is not None and not (self.left.is_rectified and self.right.is_rectified)

    @property
    def distortion_model(self) -> str:
        """The raw cameras' model (``plumb_bob`` when the images come rectified)."""
        return self.left.distortion_model if self.needs_rectification else "plumb_bob"

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "fx_px": self.fx_px,
                "fy_px": self.fy_px, "cx_px": self.cx_px, "cy_px": self.cy_px,
                "cx_right_px": self.cx_right_px, "baseline_m": self.baseline_m,
                "source": self.source,
                "rectify": self.needs_rectification, "distortion_model": self.distortion_model,
                "rectified_fov_deg": self.rectified_fov_deg}


def at_disparity_offset(xyz: np.ndarray, fb: float, delta_px: float) -> np.ndarray:
    """Stereo positions (m, camera frame; ``fb`` = fx times baseline, px m) moved along their
    rays to the depth a disparity offset ``delta_px`` larger than theirs gives, z' = fb /
    (fb / z + delta), the corrected disparity at least half MIN_DISPARITY_PX (a finite depth
    under any offset within the VO's bound); ``xyz`` itself when delta is 0."""
    if delta_px == 0.0 or len(xyz) == 0:
        return xyz
    d = fb / xyz[:, 2:]
    return xyz * (d / np.maximum(d + delta_px, 0.5 * MIN_DISPARITY_PX))
