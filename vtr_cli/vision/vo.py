"""Stereo visual odometry: frame to keyframe, guided by a motion prior, PnP, refined.

Each frame's stereo points are matched against the 3D points of the reference keyframe: when
the constant-velocity prior is trusted, by projecting the keyframe's landmarks with it and
searching a small window around each projection (guided matching); else, or when that finds
too little, by a global ratio test and PnP + RANSAC; one feature per landmark either way.
Levenberg-Marquardt refines the pose on the inliers, each within a threshold scaled to its
pyramid level, and the translation is taken again from the near landmarks alone (those whose
disparity gives their depth well). KLT refinement of the matches with a forward-backward check
was measured and left out: on the two KITTI sequences it changed the end drift by +0.3 and
-0.1 % and cost 2-3x the tracking time. So was a sliding-window bundle adjustment (the last
3-8 frames' poses and shared landmarks, left u, v and right u over the pyramid grid, Huber,
scipy's sparse least squares; commit 61854d2): it raised the KITTI end drift against poses.txt
(1.06 -> 1.18-1.39 % and 1.65 -> 1.72-1.91 %) at 4x the frame time, because the error left is
not noise a window averages: the images say each step is longer than poses.txt does (the VO's
path 1.2 % on kitti-straight, 2.3 % on kitti-05-turn), and so does a VO sharing no code with
this one (0.9 % and 2.4 %, ``make bench``'s disparity check), while the disparity agrees with
SGBM, a ZNCC fine search and KLT within 0.05 px at every pyramid level: the turn's 2.4 % is in
its poses.txt (or in calib.txt for that excerpt), not in the stereo.

The reference is the last keyframe the caller sets (a path vertex in teach), or the previous
tracked frame when tracking against it weakens; when the keyframe gives no pose, the previous
tracked frame is tried. A frame that cannot be tracked (too few inliers, or an implausible jump
against the prior) takes the prior's pose and is marked failed; the reference stays the last
good one, and the next frame is checked against a prior widened by the frames lost.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vtr_cli.logs.calib import StereoCalibration
from vtr_cli.vision.features import (
    ORB_SCALE,
    StereoFeatures,
    StereoPoints,
    expand_ranges,
    hamming,
    unique_matches,
)

RATIO = 0.8
GUIDED_RATIO = 0.9  # in a small window the second-best candidate is rarely the same point
GUIDED_HAMMING = 64  # of 256 bits
GUIDED_RADIUS_PX = 15.0  # search window around a landmark projected with the prior, per frame
REPROJECTION_PX = 1.5  # inlier threshold at pyramid level 0; level l: 1.2^l times this
MIN_INLIERS = 25
GUIDED_GATE_PX = 6.0  # the prior must put a match this close to be tried without RANSAC
GUIDED_MIN_INLIERS = 60
WEAK_INLIERS = 80  # below this, the current frame becomes the tracking reference
MAX_JUMP_M = 1.0  # a pose farther than this plus the last step's length from the prior is rejected
MAX_TURN_RAD = np.radians(20.0)
# the translation is taken from landmarks of at least this disparity (rotation from all): a
# 0.1 px disparity error (the refinement's, on texture) is 0.5 % of their depth, and on KITTI
# the far ones overstate each step (landmarks beyond 25 m by 2-5 cm a frame, under 12 m by
# under 0.5 cm, measured against poses.txt frame by frame)
NEAR_DISPARITY_PX = 20.0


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


def rotation_angle(R: np.ndarray) -> float:
    """The angle (rad) of a rotation matrix."""
    return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))


def guided_matches(K: np.ndarray, size: tuple[int, int], xyz: np.ndarray, desc: np.ndarray,
                   pts: StereoPoints, T_cur_ref: np.ndarray, radius_px: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(landmark index, current index) pairs: each landmark (``xyz`` in the reference camera's
    frame, descriptors ``desc``) projected into the current image (``K``, ``size`` = width,
    height) with ``T_cur_ref`` is matched to the most similar current feature within
    ``radius_px`` of its projection (Hamming <= GUIDED_HAMMING, ratio GUIDED_RATIO), one
    landmark per feature."""
    none = np.zeros(0, int), np.zeros(0, int)
    cam = xyz @ T_cur_ref[:3, :3].T + T_cur_ref[:3, 3]
    front = np.flatnonzero(cam[:, 2] > 0.1)
    if front.size == 0 or len(pts) == 0:
        return none
    uvw = cam[front] @ K.T
    proj = uvw[:, :2] / uvw[:, 2:]
    inside = ((proj[:, 0] > -radius_px) & (proj[:, 0] < size[0] + radius_px)
              & (proj[:, 1] > -radius_px) & (proj[:, 1] < size[1] + radius_px))
    front, proj = front[inside], proj[inside]
    # candidates from the 3 x 3 cells (of the window's size) around each projection, then the
    # exact window
    cols = int(size[0] // radius_px) + 3
    cell_of = ((pts.uv[:, 1] // radius_px + 1).astype(np.int64) * cols
               + (pts.uv[:, 0] // radius_px + 1).astype(np.int64))
    order = np.argsort(cell_of, kind="stable")
    sorted_cells = cell_of[order]
    home = ((proj[:, 1] // radius_px + 1).astype(np.int64) * cols
            + (proj[:, 0] // radius_px + 1).astype(np.int64))
    # the nine neighbour cells of every projection at once, neighbour by neighbour
    around = np.array([dy + dx for dy in (-cols, 0, cols) for dx in (-1, 0, 1)], np.int64)
    c = (around[:, None] + home[None, :]).ravel()
    qi, j = expand_ranges(np.searchsorted(sorted_cells, c, side="left"),
                          np.searchsorted(sorted_cells, c, side="right"))
    qi, ti = qi % home.size, order[j]
    near = np.sum((pts.uv[ti] - proj[qi]) ** 2, axis=1) <= radius_px ** 2
    qi, ti = qi[near], ti[near]
    q, t = unique_matches(qi, ti, hamming(desc[front[qi]], pts.desc[ti]), GUIDED_HAMMING,
                          GUIDED_RATIO)
    return front[q], t


@dataclass(frozen=True)
class VoResult:
    """One frame: the camera pose in the world, whether it was tracked, and its support: the
    matches within the level-scaled reprojection threshold after the final refinement (0 when
    no pose was found), whichever path (guided, RANSAC, previous frame) gave the pose."""

    T_world_cam: np.ndarray
    tracked: bool
    inliers: int
    points: StereoPoints


@dataclass(frozen=True)
class _Reference:
    points: StereoPoints
    T_world_cam: np.ndarray


class StereoVO:
    """Tracks the left camera's pose through a sequence of rectified stereo pairs."""

    def __init__(self, cal: StereoCalibration, T_world_cam0: np.ndarray | None = None,
                 n_features: int | None = None):
        self.features = StereoFeatures(cal, n_features)
        self.K = np.array([[cal.fx_px, 0, cal.cx_px], [0, cal.fy_px, cal.cy_px], [0, 0, 1.0]])
        self.size = (cal.width, cal.height)
        self.near_depth_m = cal.fx_px * cal.baseline_m / NEAR_DISPARITY_PX
        self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self.T0 = np.eye(4) if T_world_cam0 is None else T_world_cam0
        self._ref: _Reference | None = None  # the keyframe tracked against
        self._prev: _Reference | None = None  # the last tracked frame
        self._last_T: np.ndarray | None = None
        self._velocity = np.eye(4)  # T_prev_cur of the last step
        self._moving = False  # a tracked step gave the velocity: the motion prior is trusted
        self._lost = 0  # frames since the last tracked one
        self.failures = 0

    def set_reference(self, points: StereoPoints, T_world_cam: np.ndarray) -> None:
        """Track the next frames against these points (a keyframe)."""
        self._ref = _Reference(points, T_world_cam)

    def process(self, left: np.ndarray, right: np.ndarray) -> VoResult:
        """Track one stereo pair."""
        return self.track(self.features(left, right))

    def track(self, pts: StereoPoints) -> VoResult:
        """Track one frame from its stereo points (computed elsewhere, e.g. ahead in threads)."""
        if self._ref is None:
            self._ref = self._prev = _Reference(pts, self.T0)
            self._last_T = self.T0
            return VoResult(self.T0, True, len(pts), pts)
        prior = self._last_T @ self._velocity
        T, inliers = self._track(self._ref, pts, prior)
        if T is None and self._prev is not self._ref:
            T, inliers = self._track(self._prev, pts, prior)
        if T is None:  # the last good keyframe stays the reference
            self.failures += 1
            self._lost += 1
            self._last_T = prior
            return VoResult(prior, False, inliers, pts)
        self._velocity = inv_T(self._last_T) @ T
        self._last_T = T
        self._moving, self._lost = True, 0
        self._prev = _Reference(pts, T)
        if inliers < WEAK_INLIERS:
            self._ref = self._prev
        return VoResult(T, True, inliers, pts)

    def _thresholds(self, level: np.ndarray) -> np.ndarray:
        return REPROJECTION_PX * ORB_SCALE ** level.astype(np.float64)

    def _guided(self, obj: np.ndarray, img: np.ndarray, tol: np.ndarray, rvec: np.ndarray,
                tvec: np.ndarray):
        """Pose from the motion prior without RANSAC: matches that reproject near their
        observation under the prior are refined (LM), then the inliers are chosen again at
        their level's threshold and refined once more. None when too few agree with the prior
        (the caller then runs RANSAC)."""
        rvec, tvec = rvec.copy(), tvec.copy()
        for gate in (np.full(len(tol), GUIDED_GATE_PX), tol):
            proj = cv2.projectPoints(obj, rvec, tvec, self.K, None)[0].reshape(-1, 2)
            inl = np.flatnonzero(np.linalg.norm(proj - img, axis=1) < gate)
            if inl.size < GUIDED_MIN_INLIERS:
                return None
            rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        return rvec, tvec

    def _global_matches(self, ref: StereoPoints, pts: StereoPoints
                        ) -> tuple[np.ndarray, np.ndarray]:
        knn = self.matcher.knnMatch(pts.desc, ref.desc, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < RATIO * m[1].distance]
        if not good:
            return np.zeros(0, int), np.zeros(0, int)
        ci = np.array([m.queryIdx for m in good])
        ri = np.array([m.trainIdx for m in good])
        dist = np.array([m.distance for m in good])
        r, c = unique_matches(ri, ci, dist)  # one feature per landmark
        return r, c

    def _track(self, ref: _Reference, pts: StereoPoints, prior: np.ndarray
               ) -> tuple[np.ndarray | None, int]:
        if len(pts) < MIN_INLIERS or len(ref.points) < MIN_INLIERS:
            return None, 0
        T_cur_ref_prior = inv_T(prior) @ ref.T_world_cam
        rvec = cv2.Rodrigues(T_cur_ref_prior[:3, :3])[0]
        tvec = T_cur_ref_prior[:3, 3].reshape(3, 1).copy()
        pose = None
        if self._moving:
            ri, ci = guided_matches(self.K, self.size, ref.points.xyz, ref.points.desc, pts,
                                    T_cur_ref_prior, GUIDED_RADIUS_PX * (1 + self._lost))
            obj, img, tol = self._observations(ref, pts, ri, ci)
            if len(obj) >= GUIDED_MIN_INLIERS:
                pose = self._guided(obj, img, tol, rvec, tvec)
        if pose is None:
            ri, ci = self._global_matches(ref.points, pts)
            obj, img, tol = self._observations(ref, pts, ri, ci)
            if len(obj) < MIN_INLIERS:
                return None, 0
            ok, rvec, tvec, inl = cv2.solvePnPRansac(
                obj, img, self.K, None, rvec, tvec, useExtrinsicGuess=True,
                iterationsCount=100, reprojectionError=REPROJECTION_PX, confidence=0.999,
                flags=cv2.SOLVEPNP_ITERATIVE)
            if not ok or inl is None or len(inl) < MIN_INLIERS:
                return None, 0
            inl = inl.ravel()
            pose = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        rvec, tvec = pose
        # the inliers at their level's threshold, and a last refinement on them
        proj = cv2.projectPoints(obj, rvec, tvec, self.K, None)[0].reshape(-1, 2)
        inl = np.flatnonzero(np.linalg.norm(proj - img, axis=1) < tol)
        if inl.size < MIN_INLIERS:
            return None, 0
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        near = inl[obj[inl, 2] <= self.near_depth_m]
        if near.size >= MIN_INLIERS:
            tvec = self._translation(obj[near], img[near], rvec, tvec)
        T = ref.T_world_cam @ inv_T(to_T(rvec, tvec))
        if not self.plausible(T, prior):
            return None, 0
        return T, int(inl.size)

    def _translation(self, obj: np.ndarray, img: np.ndarray, rvec: np.ndarray,
                     tvec: np.ndarray) -> np.ndarray:
        """The translation re-estimated (Gauss-Newton, rotation fixed) from near landmarks."""
        R = cv2.Rodrigues(rvec)[0]
        t = tvec.reshape(3).astype(np.float64).copy()
        fx, fy = self.K[0, 0], self.K[1, 1]
        for _ in range(5):
            p = obj @ R.T + t
            z = p[:, 2]
            u = fx * p[:, 0] / z + self.K[0, 2]
            v = fy * p[:, 1] / z + self.K[1, 2]
            r = np.concatenate([u - img[:, 0], v - img[:, 1]])
            J = np.zeros((2 * len(z), 3))
            J[:len(z), 0] = fx / z
            J[:len(z), 2] = -fx * p[:, 0] / z ** 2
            J[len(z):, 1] = fy / z
            J[len(z):, 2] = -fy * p[:, 1] / z ** 2
            t -= np.linalg.lstsq(J, r, rcond=None)[0]
        return t.reshape(3, 1)

    def _observations(self, ref: _Reference, pts: StereoPoints, ri: np.ndarray,
                      ci: np.ndarray):
        """Landmarks (reference camera frame), their observations, inlier thresholds."""
        return (ref.points.xyz[ri].astype(np.float64), pts.uv[ci].astype(np.float64),
                self._thresholds(pts.level[ci]))

    def plausible(self, T: np.ndarray, prior: np.ndarray) -> bool:
        """Whether a pose is finite and, once the motion is known, close enough to the
        constant-velocity prior: within MAX_JUMP_M plus the last step's length, and
        MAX_TURN_RAD, each widened by the frames lost since the last tracked one."""
        if not np.all(np.isfinite(T)):
            return False
        if not self._moving:
            return True
        off = inv_T(prior) @ T
        frames = 1 + self._lost
        allowed = frames * (MAX_JUMP_M + np.linalg.norm(self._velocity[:3, 3]))
        return bool(np.linalg.norm(off[:3, 3]) <= allowed
                    and rotation_angle(off[:3, :3]) <= frames * MAX_TURN_RAD)
