"""Stereo visual odometry: frame to keyframe, guided by a motion prior, PnP, refined, with the
stereo rig's disparity offset estimated from the motion.

Each frame's stereo points are matched against the 3D points of the reference keyframe: when
the constant-velocity prior is trusted, by projecting the keyframe's landmarks with it and
searching a small window around each projection (guided matching); else, or when that finds
too little, by a global ratio test and PnP + RANSAC; one feature per landmark either way.
Levenberg-Marquardt refines the pose on the inliers, each within a threshold scaled to its
pyramid level.

Depth is fb / (disparity + offset), the offset estimated online (``disparity_offset_px``): a
rectified pair whose right principal point is off by a fraction of a pixel gives every matcher
the same wrong disparity, which no image-based refinement can see, but motion tells it:
landmarks near and far then disagree about each step's length (docs/design/vision.md gives
what was measured and what was rejected).

The reference is the last keyframe the caller sets (a path vertex in teach), or the previous
tracked frame when tracking against it weakens; when the keyframe gives no pose, the previous
tracked frame is tried. A frame that cannot be tracked (too few inliers, or an implausible jump
against the prior) takes the prior's pose and is marked failed; the reference stays the last
good one, and the next frame is checked against a prior widened by the frames lost.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from vtr_cli.logs.calib import StereoCalibration
from vtr_cli.vision.features import (
    ORB_SCALE,
    StereoFeatures,
    StereoPoints,
    at_disparity_offset,
    expand_ranges,
    hamming,
    unique_matches,
)
from vtr_cli.vision.limits import MAX_OFFSET_PX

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
# the stereo disparity offset (px) is estimated online (see StereoVO.disparity_offset_px) from a
# prior of 0 with this standard deviation: a rectified rig's principal points are calibrated to
# a few tenths of a pixel, so one pixel is a generous prior that the first frames' evidence
# outweighs
OFFSET_PRIOR_PX = 1.0
# and kept within +-MAX_OFFSET_PX (vision.limits)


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
    if front.size == 0:
        return none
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
    # each cell's slice of the sorted cells (what searchsorted left and right give) from a
    # table of the cells' counts: a binary search per query was most of this function's time
    first = min(int(c.min()), int(sorted_cells[0]))
    ends = np.zeros(max(int(c.max()), int(sorted_cells[-1])) - first + 2, np.int64)
    np.cumsum(np.bincount(sorted_cells - first, minlength=ends.size - 1), out=ends[1:])
    qi, j = expand_ranges(ends[c - first], ends[c - first + 1])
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
    offset_px: float  # the disparity offset the points' depths were corrected with


class StereoVO:
    """Tracks the left camera's pose through a sequence of rectified stereo pairs."""

    def __init__(self, cal: StereoCalibration, T_world_cam0: np.ndarray | None = None,
                 n_features: int | None = None):
        self.features = StereoFeatures(cal, n_features)
        self.K = np.array([[cal.fx_px, 0, cal.cx_px], [0, cal.fy_px, cal.cy_px], [0, 0, 1.0]])
        self.size = (cal.width, cal.height)
        self.fb = cal.fx_px * cal.baseline_m  # depth (m) times disparity (px)
        self.T0 = np.eye(4) if T_world_cam0 is None else T_world_cam0
        self._ref: _Reference | None = None  # the keyframe tracked against
        self._prev: _Reference | None = None  # the last tracked frame
        self._last_T: np.ndarray | None = None
        self._velocity = np.eye(4)  # T_prev_cur of the last step
        self._moving = False  # a tracked step gave the velocity: the motion prior is trusted
        self._lost = 0  # frames since the last tracked one
        self.failures = 0
        # the disparity offset's information (1/px^2) and information-weighted sum of the
        # tracked frames' estimates, from the prior (0 px, OFFSET_PRIOR_PX): constant memory
        self._offset_info = 1.0 / OFFSET_PRIOR_PX ** 2
        self._offset_sum = 0.0

    @property
    def disparity_offset_px(self) -> float:
        """The offset (px) added to every measured disparity before it gives depth: the error
        of the rectified right camera's principal point (or of the rectification), which no
        matcher sees (every matcher measures the same disparity) but motion does: under a
        wrong offset, near and far landmarks disagree about each step's length (a +0.2 px
        offset puts a landmark of 10 px disparity 2 % too far, one of 100 px 0.2 %). Each
        tracked frame's estimate (see ``_offset_evidence``) is averaged by its information
        with the others and the prior, within MAX_OFFSET_PX."""
        return float(np.clip(self._offset_sum / self._offset_info, -MAX_OFFSET_PX,
                             MAX_OFFSET_PX))

    def corrected(self, points: StereoPoints) -> StereoPoints:
        """``points`` (depths as StereoFeatures measures them) with depths from their
        disparity plus the current offset."""
        return replace(points, xyz=self._rescaled(points.xyz, 0.0))

    def _rescaled(self, xyz: np.ndarray, from_px: float) -> np.ndarray:
        """Positions (m) made with disparity offset ``from_px``, at the depth the current
        offset gives (``features.at_disparity_offset``)."""
        return at_disparity_offset(xyz, self.fb, self.disparity_offset_px - from_px)

    def set_reference(self, points: StereoPoints, T_world_cam: np.ndarray) -> None:
        """Track the next frames against these points (a keyframe), as the last ``track``
        gave them (their depths corrected with the current disparity offset)."""
        self._ref = _Reference(points, T_world_cam, self.disparity_offset_px)

    def process(self, left: np.ndarray, right: np.ndarray) -> VoResult:
        """Track one stereo pair."""
        return self.track(self.features(left, right))

    def track(self, pts: StereoPoints) -> VoResult:
        """Track one frame from its stereo points (computed elsewhere, e.g. ahead in threads,
        with their measured disparity). The result's points have their depths corrected with
        the disparity offset as this frame leaves it."""
        if self._ref is None:
            pts = self.corrected(pts)
            self._ref = self._prev = _Reference(pts, self.T0, self.disparity_offset_px)
            self._last_T = self.T0
            return VoResult(self.T0, True, len(pts), pts)
        prior = self._last_T @ self._velocity
        T, inliers, evidence = self._track(self._ref, pts, prior)
        if T is None and self._prev is not self._ref:
            T, inliers, evidence = self._track(self._prev, pts, prior)
        if T is None:  # the last good keyframe stays the reference
            self.failures += 1
            self._lost += 1
            self._last_T = prior
            return VoResult(prior, False, inliers, self.corrected(pts))
        estimate, info = evidence
        self._offset_info += info
        self._offset_sum += info * estimate
        pts = self.corrected(pts)
        self._velocity = inv_T(self._last_T) @ T
        self._last_T = T
        self._moving, self._lost = True, 0
        self._prev = _Reference(pts, T, self.disparity_offset_px)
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
        """(landmark index, current index) pairs: each current feature's nearest landmark by
        Hamming distance when it beats the second nearest by RATIO, one feature per landmark.
        The two nearest are cv2.BFMatcher's knnMatch (k = 2) as arrays: the batchDistance it
        runs, without a DMatch object per feature to build and read back under the GIL."""
        if len(ref.desc) < 2 or len(pts.desc) == 0:  # no second nearest: knnMatch's none
            return np.zeros(0, int), np.zeros(0, int)
        dist, nearest = cv2.batchDistance(pts.desc, ref.desc, cv2.CV_32S,
                                          normType=cv2.NORM_HAMMING, K=2, update=0,
                                          crosscheck=False)
        d = dist.astype(np.float64)  # as DMatch.distance: unique_matches keeps ties stable
        ci = np.flatnonzero((nearest[:, 1] >= 0) & (d[:, 0] < RATIO * d[:, 1]))
        if ci.size == 0:
            return np.zeros(0, int), np.zeros(0, int)
        return unique_matches(nearest[ci, 0].astype(np.int64), ci, d[ci, 0])

    def _track(self, ref: _Reference, pts: StereoPoints, prior: np.ndarray
               ) -> tuple[np.ndarray | None, int, tuple[float, float]]:
        """The current frame's pose against ``ref``, its inlier count and its evidence on the
        disparity offset (``_offset_evidence``); (None, 0, no evidence) when it fails."""
        none = None, 0, (0.0, 0.0)
        if len(pts) < MIN_INLIERS or len(ref.points) < MIN_INLIERS:
            return none
        xyz = self._rescaled(ref.points.xyz, ref.offset_px)  # at the current offset
        T_cur_ref_prior = inv_T(prior) @ ref.T_world_cam
        rvec = cv2.Rodrigues(T_cur_ref_prior[:3, :3])[0]
        tvec = T_cur_ref_prior[:3, 3].reshape(3, 1).copy()
        pose = None
        if self._moving:
            ri, ci = guided_matches(self.K, self.size, xyz, ref.points.desc, pts,
                                    T_cur_ref_prior, GUIDED_RADIUS_PX * (1 + self._lost))
            obj, img, tol = self._observations(xyz, pts, ri, ci)
            if len(obj) >= GUIDED_MIN_INLIERS:
                pose = self._guided(obj, img, tol, rvec, tvec)
        if pose is None:
            ri, ci = self._global_matches(ref.points, pts)
            obj, img, tol = self._observations(xyz, pts, ri, ci)
            if len(obj) < MIN_INLIERS:
                return none
            ok, rvec, tvec, inl = cv2.solvePnPRansac(
                obj, img, self.K, None, rvec, tvec, useExtrinsicGuess=True,
                iterationsCount=100, reprojectionError=REPROJECTION_PX, confidence=0.999,
                flags=cv2.SOLVEPNP_ITERATIVE)
            if not ok or inl is None or len(inl) < MIN_INLIERS:
                return none
            inl = inl.ravel()
            pose = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        rvec, tvec = pose
        # the inliers at their level's threshold, and a last refinement on them
        proj = cv2.projectPoints(obj, rvec, tvec, self.K, None)[0].reshape(-1, 2)
        inl = np.flatnonzero(np.linalg.norm(proj - img, axis=1) < tol)
        if inl.size < MIN_INLIERS:
            return none
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        T = ref.T_world_cam @ inv_T(to_T(rvec, tvec))
        if not self.plausible(T, prior):
            return none
        return T, int(inl.size), self._offset_evidence(obj[inl], img[inl], tol[inl], rvec, tvec)

    def _offset_evidence(self, obj: np.ndarray, img: np.ndarray, tol: np.ndarray,
                         rvec: np.ndarray, tvec: np.ndarray) -> tuple[float, float]:
        """One frame's estimate of the disparity offset (px) and its information (1/px^2):
        one Gauss-Newton step of the inliers' reprojection error jointly in the pose and a
        correction of the offset (landmarks ``obj``, made at the current offset, moving
        along their rays as it changes), each weighted by its pyramid level's variance
        (``tol`` ~ 1.2^level) times the frame's own residual scale (MAD); the offset's
        information is the pose's Schur complement, small when the motion does not tell
        near from far (a parked or only turning camera)."""
        R = cv2.Rodrigues(rvec)[0]
        P = obj @ R.T + tvec.reshape(3)
        x, y, z = P.T
        fx, fy = self.K[0, 0], self.K[1, 1]
        r = np.column_stack([fx * x / z + self.K[0, 2] - img[:, 0],
                             fy * y / z + self.K[1, 2] - img[:, 1]])
        J_p = np.zeros((len(z), 2, 3))  # the projection's derivative in the camera frame
        J_p[:, 0, 0], J_p[:, 0, 2] = fx / z, -fx * x / z ** 2
        J_p[:, 1, 1], J_p[:, 1, 2] = fy / z, -fy * y / z ** 2
        dP = np.zeros((len(z), 3, 7))  # P's derivative in (rotation, translation, offset)
        dP[:, 0, 1], dP[:, 0, 2] = z, -y
        dP[:, 1, 0], dP[:, 1, 2] = -z, x
        dP[:, 2, 0], dP[:, 2, 1] = y, -x
        dP[:, :, 3:6] = np.eye(3)
        dP[:, :, 6] = -(obj @ R.T) * (obj[:, 2:] / self.fb)  # dz/d(offset) = -z^2 / fb
        J = np.einsum("nij,njk->nik", J_p, dP).reshape(-1, 7)
        scale = np.repeat(tol / REPROJECTION_PX, 2)  # 1.2^level
        sigma = max(1.4826 * float(np.median(np.abs(r.ravel()) / scale)), 0.05)
        w = 1.0 / (sigma * scale) ** 2
        H = J.T @ (J * w[:, None])
        try:
            cov = np.linalg.inv(H)
        except np.linalg.LinAlgError:
            return 0.0, 0.0
        if not np.all(np.isfinite(cov)) or cov[6, 6] <= 0:
            return 0.0, 0.0
        step = -cov @ (J.T @ (w * r.ravel()))
        return self.disparity_offset_px + float(step[6]), 1.0 / float(cov[6, 6])

    def _observations(self, xyz: np.ndarray, pts: StereoPoints, ri: np.ndarray,
                      ci: np.ndarray):
        """Landmarks (``xyz``: the reference's, in its camera frame), their observations,
        inlier thresholds."""
        return (xyz[ri].astype(np.float64), pts.uv[ci].astype(np.float64),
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
