"""Relocalization of a stereo frame against the keyframes of a taught map (paper section III).

The frame's features are matched (ORB, ratio test) against the landmarks of a vertex's keyframe
and of its neighbours; PnP + RANSAC, refined by Levenberg-Marquardt, gives the camera's pose in
the vertex frame, and from it, through the extrinsic, the robot's: the path-tracking errors are
that pose projected into the vertex plane, exactly as the truth-localized loop computes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vtr_cli.geometry import PathErrors
from vtr_cli.logs.calib import StereoCalibration
from vtr_cli.store.keyframes import Keyframe
from vtr_cli.store.mapstore import VtrMap
from vtr_cli.vision.features import StereoPoints
from vtr_cli.vision.vo import inv_T, to_T

RATIO = 0.8
REPROJECTION_PX = 2.0
MIN_INLIERS = 20
ACCEPT_INLIERS = 100  # a pose this well supported by the first keyframe tried is taken at once


@dataclass(frozen=True)
class Relocalization:
    """The robot relative to a vertex: pose, errors, and how well it was supported."""

    vertex: int
    T_vertex_base: np.ndarray
    inliers: int
    errors: PathErrors


class Relocalizer:
    """Relocalizes frames against a map's keyframes (loaded block by block as needed)."""

    def __init__(self, vmap: VtrMap, cal: StereoCalibration, T_base_cam: np.ndarray,
                 neighbours: int = 1):
        if vmap.keyframes is None:
            raise ValueError("the map has no keyframes (teach it from a stereo log)")
        self.vmap = vmap
        self.K = np.array([[cal.fx_px, 0, cal.cx_px], [0, cal.fy_px, cal.cy_px], [0, 0, 1.0]])
        self.T_base_cam = T_base_cam
        self.T_cam_base = inv_T(T_base_cam)
        self.neighbours = neighbours
        self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING)

    def localize(self, pts: StereoPoints, vertex: int, neighbours: int | None = None,
                 stride: int = 1) -> Relocalization | None:
        """The best-supported pose against ``vertex`` and its ``neighbours`` (every ``stride``-th
        vertex of the window); None when none of them gives one.

        ``vertex`` itself is tried first: when it gives ``ACCEPT_INLIERS`` inliers the
        neighbours are not needed (the usual case, and a third of the cost).
        """
        n = len(self.vmap.vertices)
        k = self.neighbours if neighbours is None else neighbours
        window = range(max(vertex - k, 0), min(vertex + k, n - 1) + 1, stride)
        best: Relocalization | None = None
        for v in sorted(window, key=lambda v: abs(v - vertex)):
            r = self.against(pts, self.vmap.keyframes[v], v)
            if r is not None and (best is None or r.inliers > best.inliers):
                best = r
                if v == vertex and r.inliers >= ACCEPT_INLIERS:
                    break
        return best

    def against(self, pts: StereoPoints, kf: Keyframe, v: int = -1) -> Relocalization | None:
        """The pose of the frame relative to keyframe ``kf`` (landmarks in its base frame)."""
        if len(kf) < MIN_INLIERS or len(pts) < MIN_INLIERS:
            return None
        knn = self.matcher.knnMatch(pts.desc, kf.desc, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < RATIO * m[1].distance]
        if len(good) < MIN_INLIERS:
            return None
        # landmarks are in the vertex (base_link) frame: into the keyframe camera's frame first
        xyz_v = np.float64([kf.xyz[m.trainIdx] for m in good])
        obj = (self.T_cam_base[:3, :3] @ xyz_v.T).T + self.T_cam_base[:3, 3]
        img = np.float64([pts.uv[m.queryIdx] for m in good])
        ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, self.K, None, iterationsCount=200,
                                                 reprojectionError=REPROJECTION_PX,
                                                 confidence=0.999, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok or inl is None or len(inl) < MIN_INLIERS:
            return None
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        T_cur_kfcam = to_T(rvec, tvec)  # keyframe-camera points -> current camera
        T_vertex_base = self.T_base_cam @ inv_T(T_cur_kfcam) @ self.T_cam_base
        if not np.all(np.isfinite(T_vertex_base)):
            return None
        heading = math.atan2(T_vertex_base[1, 0], T_vertex_base[0, 0])
        errors = PathErrors(float(T_vertex_base[0, 3]), float(T_vertex_base[1, 3]), heading)
        return Relocalization(v, T_vertex_base, len(inl), errors)
