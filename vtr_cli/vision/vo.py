"""Stereo visual odometry: frame to keyframe, PnP + RANSAC, refined, with a motion prior.

Each frame's stereo points are matched (ORB, ratio test) against the 3D points of the reference
keyframe; ``solvePnPRansac`` estimates the pose and Levenberg-Marquardt refines it on the
inliers. The reference is the last keyframe the caller sets (a path vertex in teach), or the
previous frame when tracking against it weakens. A frame that cannot be tracked (too few inliers,
or an implausible jump against the constant-velocity prior) takes the prior's pose, is marked
failed, and becomes the new reference, so tracking re-initialises from there.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vtr_cli.logs.calib import StereoCalibration
from vtr_cli.vision.features import StereoFeatures, StereoPoints

RATIO = 0.8
REPROJECTION_PX = 1.5
MIN_INLIERS = 25
GUIDED_GATE_PX = 6.0  # the prior must put a match this close to be tried without RANSAC
GUIDED_MIN_INLIERS = 60
WEAK_INLIERS = 80  # below this, the current frame becomes the tracking reference
MAX_JUMP_M = 1.0  # a pose farther than this plus the last step's length from the prior is rejected
MAX_TURN_RAD = np.radians(20.0)


def to_T(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = np.asarray(tvec).ravel()
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


@dataclass(frozen=True)
class VoResult:
    """One frame: the camera pose in the world, whether it was tracked, with how many inliers."""

    T_world_cam: np.ndarray
    tracked: bool
    inliers: int
    points: StereoPoints


class StereoVO:
    """Tracks the left camera's pose through a sequence of rectified stereo pairs."""

    def __init__(self, cal: StereoCalibration, T_world_cam0: np.ndarray | None = None,
                 n_features: int | None = None):
        self.features = StereoFeatures(cal, n_features)
        self.K = np.array([[cal.fx_px, 0, cal.cx_px], [0, cal.fy_px, cal.cy_px], [0, 0, 1.0]])
        self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self.T0 = np.eye(4) if T_world_cam0 is None else T_world_cam0
        self._ref: tuple[StereoPoints, np.ndarray] | None = None
        self._last_T: np.ndarray | None = None
        self._velocity = np.eye(4)  # T_prev_cur of the last step
        self._steps = 0  # tracked steps in a row: the motion prior is trusted after one
        self.failures = 0

    def set_reference(self, points: StereoPoints, T_world_cam: np.ndarray) -> None:
        """Track the next frames against these points (a keyframe)."""
        self._ref = (points, T_world_cam)

    def process(self, left: np.ndarray, right: np.ndarray) -> VoResult:
        """Track one stereo pair."""
        return self.track(self.features(left, right))

    def track(self, pts: StereoPoints) -> VoResult:
        """Track one frame from its stereo points (computed elsewhere, e.g. ahead in threads)."""
        if self._ref is None:
            self._ref = (pts, self.T0)
            self._last_T = self.T0
            return VoResult(self.T0, True, len(pts), pts)
        prior = self._last_T @ self._velocity
        T, inliers = self._track(pts, prior)
        tracked = T is not None
        if not tracked:
            self.failures += 1
            T = prior
        self._velocity = inv_T(self._last_T) @ T
        self._last_T = T
        self._steps = self._steps + 1 if tracked else 0
        if not tracked or inliers < WEAK_INLIERS:
            self._ref = (pts, T)
        return VoResult(T, tracked, inliers, pts)

    def _guided(self, obj: np.ndarray, img: np.ndarray, rvec: np.ndarray, tvec: np.ndarray):
        """Pose from the motion prior without RANSAC: matches that reproject near their
        observation under the prior are refined (LM), then the inliers are chosen again at
        REPROJECTION_PX and refined once more. None when too few agree with the prior (the
        caller then runs RANSAC)."""
        rvec, tvec = rvec.copy(), tvec.copy()
        for gate in (GUIDED_GATE_PX, REPROJECTION_PX):
            proj = cv2.projectPoints(obj, rvec, tvec, self.K, None)[0].reshape(-1, 2)
            inl = np.flatnonzero(np.linalg.norm(proj - img, axis=1) < gate)
            if inl.size < GUIDED_MIN_INLIERS:
                return None
            rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        proj = cv2.projectPoints(obj, rvec, tvec, self.K, None)[0].reshape(-1, 2)
        inl = np.flatnonzero(np.linalg.norm(proj - img, axis=1) < REPROJECTION_PX)
        return (rvec, tvec, inl) if inl.size >= GUIDED_MIN_INLIERS else None

    def _track(self, pts: StereoPoints, prior: np.ndarray) -> tuple[np.ndarray | None, int]:
        ref_pts, T_world_ref = self._ref
        if len(pts) < MIN_INLIERS or len(ref_pts) < MIN_INLIERS:
            return None, 0
        knn = self.matcher.knnMatch(pts.desc, ref_pts.desc, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < RATIO * m[1].distance]
        if len(good) < MIN_INLIERS:
            return None, len(good)
        obj = np.float64([ref_pts.xyz[m.trainIdx] for m in good])
        img = np.float64([pts.uv[m.queryIdx] for m in good])
        T_cur_ref_prior = inv_T(prior) @ T_world_ref
        rvec = cv2.Rodrigues(T_cur_ref_prior[:3, :3])[0]
        tvec = T_cur_ref_prior[:3, 3].reshape(3, 1).copy()
        guided = self._guided(obj, img, rvec, tvec) if self._steps > 0 else None
        if guided is not None:
            rvec, tvec, inl = guided
        else:
            ok, rvec, tvec, inl = cv2.solvePnPRansac(
                obj, img, self.K, None, rvec, tvec, useExtrinsicGuess=True,
                iterationsCount=100, reprojectionError=REPROJECTION_PX, confidence=0.999,
                flags=cv2.SOLVEPNP_ITERATIVE)
            if not ok or inl is None or len(inl) < MIN_INLIERS:
                return None, 0 if inl is None else len(inl)
            inl = inl.ravel()
            rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        T = T_world_ref @ inv_T(to_T(rvec, tvec))
        off = inv_T(prior) @ T  # how far the estimate is from the constant-velocity prior
        turn = np.arccos(np.clip((np.trace(off[:3, :3]) - 1) / 2, -1.0, 1.0))
        # the gate needs a motion history: the first tracked step only has to be finite
        allowed = MAX_JUMP_M + np.linalg.norm(self._velocity[:3, 3])
        if not np.all(np.isfinite(T)) or (self._steps > 0 and (
                np.linalg.norm(off[:3, 3]) > allowed or turn > MAX_TURN_RAD)):
            return None, len(inl)
        return T, len(inl)
