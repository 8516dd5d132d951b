"""Relocalization of a stereo frame against the keyframes of a taught map (paper section III).

The frame's features are matched (ORB, ratio test, one feature per landmark) against the
landmarks of a vertex's keyframe and of its neighbours; PnP + RANSAC gives a first pose, the
landmarks projected with it are matched again in a small window (guided), and
Levenberg-Marquardt refines the pose on the inliers, each within a threshold scaled to its
pyramid level. That is the camera's pose in the vertex frame, and from it, through the
extrinsic, the robot's: the path-tracking errors are that pose projected into the vertex plane,
exactly as the truth-localized loop computes them. A pose is accepted only when it is plausible
(gated like the VO): near the vertex it was matched to, facing its way, and, when the caller
gives a predicted pose, near that.

With experiences (``vtr_cli.store.experiences``: keyframes earlier repeats took, landmarks in
the vertex frame) a vertex has several keyframes. They are ranked by how well their pass (the
trial that took them, 0 the teach pass) matched at the last localized frames, then by recency
(MacTavish et al., "Selective memory", 2017: the pass that matched here a moment ago is the one
most like the present light); each frame tries at most ``EXPERIENCE_BUDGET`` of the vertex's,
always the teach keyframe among them and one more in turn, and its neighbours' best-ranked.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, replace

import cv2
import numpy as np

from vtr_cli.geometry import PathErrors, T_from_rotvec, invert, rotation_angle, yaw_of
from vtr_cli.model.camera import StereoCalibration, at_disparity_offset
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.model.localization import MAX_PRIOR_JUMP_M
from vtr_cli.store.experiences import TEACH, ExperienceStore, NewExperience, views_wanted
from vtr_cli.store.mapstore import VtrMap
from vtr_cli.vision.features import ORB_SCALE, StereoPoints, unique_matches
from vtr_cli.vision.vo import guided_matches

RATIO = 0.8
REPROJECTION_PX = 2.0  # at pyramid level 0; level l: 1.2^l times this
# RANSAC: 1,000 draws find an all-inlier minimal sample with 99.9 % confidence down to an inlier
# ratio of 0.3 (ln(0.001) / ln(1 - 0.3^4) = 850); OpenCV stops sooner on easy frames.
RANSAC_ITERATIONS = 1000
# counts of unique matches (one feature per landmark): a wrong pose collects a few chance
# agreements within 2 px; 20 distinct landmarks is far above them.
MIN_INLIERS = 20
ACCEPT_INLIERS = 100  # a pose this well supported by the first keyframe tried is taken at once
GUIDED_RADIUS_PX = 10.0  # re-matching window around landmarks projected with the RANSAC pose
# gates: a robot repeating a route is near the vertex it matched and faces its way; one farther
# or turned more than this left the corridor the controller corrects within
MAX_OFFSET_M = 3.0
MAX_HEADING_RAD = math.radians(45.0)
MAX_PRIOR_TURN_RAD = math.radians(15.0)
# keyframes of the vertex tried a frame: the best-ranked, the teach one and one more in turn;
# with the neighbours' best-ranked that is at most 5 matches, against 3 teach-only: a frame's
# cost with experiences stays within twice the teach-only one
EXPERIENCE_BUDGET = 3
RECENT_FRAMES = 5  # the ranking's memory: half a second at 10 Hz, a few vertices' worth
# a vertex's nearest localized frame with fewer inliers than this is a view the map holds
# poorly, and becomes an experience: twice the count a frame is taken at at once
# (ACCEPT_INLIERS), so that the next trial's light, which may halve the inliers again, still
# finds a keyframe it is taken at
ADD_BELOW_INLIERS = 2 * ACCEPT_INLIERS


@dataclass(frozen=True)
class Relocalization:
    """The robot relative to a vertex: pose, errors, and how well it was supported."""

    vertex: int
    T_vertex_base: np.ndarray
    inliers: int
    errors: PathErrors
    experience: int = TEACH  # the keyframe that gave it: TEACH or an experience id


class Relocalizer:
    """Relocalizes frames against a map's keyframes (loaded block by block as needed) and, with
    ``experiences``, against those too."""

    def __init__(self, vmap: VtrMap, cal: StereoCalibration, T_base_cam: np.ndarray,
                 neighbours: int = 1, experiences: ExperienceStore | None = None,
                 budget: int = EXPERIENCE_BUDGET):
        if vmap.keyframes is None:
            raise ValueError("the map has no keyframes (teach it from a stereo log)")
        self.vmap = vmap
        self.experiences = experiences if experiences is not None and len(experiences) else None
        self.budget = budget
        self.recent: deque[tuple[int, int]] = deque(maxlen=RECENT_FRAMES)  # (pass, inliers)
        self.turn = 0  # frames not taken at once so far: which experiences take their turn
        self.K = np.array([[cal.fx_px, 0, cal.cx_px], [0, cal.fy_px, cal.cy_px], [0, 0, 1.0]])
        self.size = (cal.width, cal.height)
        self.fb = cal.fx_px * cal.baseline_m  # depth (m) times disparity (px)
        self.T_base_cam = T_base_cam
        self.T_cam_base = invert(T_base_cam)
        self.neighbours = neighbours
        self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING)

    def corrected(self, pts: StereoPoints) -> StereoPoints:
        """A live frame's points (depths as StereoFeatures measures them) at the map's
        disparity offset, the depths its keyframes have: what the caller relocalizes, keeps
        for VO between live frames and offers as experiences (from raw depths, experiences
        and teach keyframes of one map disagreed by the offset's share of each disparity).
        Relocalization itself reads only their image positions."""
        return replace(pts, xyz=at_disparity_offset(pts.xyz, self.fb,
                                                    self.vmap.info.disparity_offset_px))

    def localize(self, pts: StereoPoints, vertex: int, neighbours: int | None = None,
                 stride: int = 1, prior: np.ndarray | None = None,
                 prior_jump_m: float = MAX_PRIOR_JUMP_M) -> Relocalization | None:
        """The best-supported plausible pose against ``vertex`` and its ``neighbours`` (every
        ``stride``-th vertex of the window); None when none of them gives one. ``prior``
        (T_vertex_base predicted relative to ``vertex``, e.g. from the robot's motion) rejects
        poses farther than ``prior_jump_m`` or MAX_PRIOR_TURN_RAD from it.

        ``vertex`` itself is tried first: when it gives ``ACCEPT_INLIERS`` inliers the
        neighbours are not needed (the usual case, and a third of the cost). Of ``vertex``, up
        to ``budget`` keyframes are tried (:meth:`ranked`; the first that gives
        ``ACCEPT_INLIERS`` ends the search), of each neighbour the best-ranked.
        """
        n = len(self.vmap.vertices)
        k = self.neighbours if neighbours is None else neighbours
        # every stride-th vertex counted from ``vertex`` itself (tried first), clipped to the map
        lo = vertex - min(k, vertex) // stride * stride
        window = range(lo, min(vertex + k, n - 1) + 1, stride)
        best: Relocalization | None = None
        for v in sorted(window, key=lambda v: abs(v - vertex)):
            for e in self.ranked(v, self.budget if v == vertex else 1):
                kf = self.vmap.keyframes[v] if e == TEACH else self.experiences.keyframe(e)
                r = self.against(pts, kf, v, e)
                if r is None or not self.plausible(r, vertex, prior, prior_jump_m):
                    continue
                if best is None or r.inliers > best.inliers:
                    best = r
                    if v == vertex and r.inliers >= ACCEPT_INLIERS:
                        break
            if best is not None and best.vertex == vertex and best.inliers >= ACCEPT_INLIERS:
                break
        if best is None or best.inliers < ACCEPT_INLIERS:
            self.turn += 1  # not taken at once: the next frame tries other experiences
        if best is not None:
            self.recent.append((self._pass(best.experience), best.inliers))
        return best

    def _pass(self, e: int) -> int:
        """The trial whose keyframe ``e`` is (0: the teach pass)."""
        return 0 if e == TEACH else self.experiences.entries[e].trial

    def ranked(self, v: int, budget: int) -> list[int]:
        """Up to ``budget`` keyframes of vertex ``v`` to try, most likely to match first: by
        the inliers their pass gave at the last ``RECENT_FRAMES`` localized frames, then the
        most recent pass; the teach keyframe always among them (the route's own view); the
        others after the first take turns from frame to frame (``turn``), so that a pass
        that would match better than the ones ranked first is found and rises."""
        if self.experiences is None or not self.experiences.at(v):
            return [TEACH]
        score = Counter()
        for p, inl in self.recent:
            score[p] += inl
        order = sorted([(score[e.trial], e.trial, e.id) for e in self.experiences.at(v)]
                       + [(score[0], 0, TEACH)], reverse=True)
        ids = [i for *_, i in order]
        rest = ids[1:]
        k = self.turn % len(rest)
        ids = [ids[0], *rest[k:], *rest[:k]][:budget]
        if TEACH not in ids and budget > 1:
            ids[-1] = TEACH
        return ids

    def plausible(self, r: Relocalization, vertex: int, prior: np.ndarray | None,
                  prior_jump_m: float = MAX_PRIOR_JUMP_M) -> bool:
        """Whether a pose found against vertex ``r.vertex`` is near that vertex, faces its way
        and, with a ``prior`` relative to ``vertex``, agrees with it."""
        T = r.T_vertex_base
        if np.linalg.norm(T[:3, 3]) > MAX_OFFSET_M or rotation_angle(T[:3, :3]) > MAX_HEADING_RAD:
            return False
        if prior is None:
            return True
        verts = self.vmap.vertices
        T_vertex = invert(verts.T_map_vertex(vertex)) @ verts.T_map_vertex(r.vertex) @ T
        off = invert(prior) @ T_vertex
        return bool(np.linalg.norm(off[:3, 3]) <= prior_jump_m
                    and rotation_angle(off[:3, :3]) <= MAX_PRIOR_TURN_RAD)

    def against(self, pts: StereoPoints, kf: Keyframe, v: int = -1,
                experience: int = TEACH) -> Relocalization | None:
        """The pose of the frame relative to keyframe ``kf`` (landmarks in the vertex's base
        frame; ``experience``: which keyframe of vertex ``v`` it is)."""
        if len(kf) < MIN_INLIERS or len(pts) < MIN_INLIERS:
            return None
        knn = self.matcher.knnMatch(pts.desc, kf.desc, k=2)
        good = [m[0] for m in knn if len(m) == 2 and m[0].distance < RATIO * m[1].distance]
        if len(good) < MIN_INLIERS:
            return None
        ki, ci = unique_matches(np.array([m.trainIdx for m in good]),
                                np.array([m.queryIdx for m in good]),
                                np.array([m.distance for m in good]))
        if ki.size < MIN_INLIERS:
            return None
        # landmarks are in the vertex (base_link) frame: into the keyframe camera's frame first
        obj_all = kf.xyz.astype(np.float64) @ self.T_cam_base[:3, :3].T + self.T_cam_base[:3, 3]
        obj, img = obj_all[ki], pts.uv[ci].astype(np.float64)
        ok, rvec, tvec, inl = cv2.solvePnPRansac(obj, img, self.K, None,
                                                 iterationsCount=RANSAC_ITERATIONS,
                                                 reprojectionError=REPROJECTION_PX,
                                                 confidence=0.999, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok or inl is None or len(inl) < MIN_INLIERS:
            return None
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        # guided: every landmark projected with this pose, matched again near its projection
        gk, gc = guided_matches(self.K, self.size, obj_all, kf.desc, pts, T_from_rotvec(rvec, tvec),
                                GUIDED_RADIUS_PX)
        if gk.size >= ki.size:
            obj, img = obj_all[gk], pts.uv[gc].astype(np.float64)
            tol = REPROJECTION_PX * ORB_SCALE ** pts.level[gc].astype(np.float64)
        else:
            tol = REPROJECTION_PX * ORB_SCALE ** pts.level[ci].astype(np.float64)
        proj = cv2.projectPoints(obj, rvec, tvec, self.K, None)[0].reshape(-1, 2)
        inl = np.flatnonzero(np.linalg.norm(proj - img, axis=1) < tol)
        if inl.size < MIN_INLIERS:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        T_cur_kfcam = T_from_rotvec(rvec, tvec)  # keyframe-camera points -> current camera
        T_vertex_base = self.T_base_cam @ invert(T_cur_kfcam) @ self.T_cam_base
        if not np.all(np.isfinite(T_vertex_base)):
            return None
        heading = yaw_of(T_vertex_base)
        errors = PathErrors(float(T_vertex_base[0, 3]), float(T_vertex_base[1, 3]), heading)
        return Relocalization(v, T_vertex_base, int(inl.size), errors, experience)


class ExperienceCollector:
    """What a repeat saw, for the map's experiences: per vertex the localized frame nearest it
    (its keyframe, chained into the vertex frame through the frame's estimated pose, so that
    errors stay errors to the taught route), whether a frame nearest it was taken at once, and
    how many frames each experience localized. A frame counts for the vertex nearest it, not
    the one whose keyframe matched it (a frame midway between two vertices is often tried at,
    and matched by, the other): its view and its fix are kept under one vertex, the one the
    rule of :func:`views_wanted` asks about."""

    def __init__(self, vmap: VtrMap, T_base_cam: np.ndarray):
        self.vertices = vmap.vertices
        self.T_base_cam = T_base_cam
        self.matched: Counter[int] = Counter()
        self.fixed_at: set[int] = set()  # vertices nearest a frame taken at once
        self.held = vmap.experiences.at  # the experiences a vertex already holds
        self._nearest: dict[int, tuple[float, StereoPoints | None, np.ndarray]] = {}

    def offer(self, pts: StereoPoints, r: Relocalization) -> None:
        """A localized frame: counted for its experience, and kept if nearest its vertex."""
        if r.experience != TEACH:
            self.matched[r.experience] += 1
        verts = self.vertices
        T_map_base = verts.T_map_vertex(r.vertex) @ r.T_vertex_base
        near = range(max(r.vertex - 2, 0), min(r.vertex + 2, len(verts) - 1) + 1)
        u = min(near, key=lambda v: math.hypot(verts.x_m[v] - T_map_base[0, 3],
                                               verts.y_m[v] - T_map_base[1, 3]))
        if r.inliers >= ACCEPT_INLIERS:  # the map's views hold the place of u: a fix at once
            self.fixed_at.add(u)
        T_u_base = invert(verts.T_map_vertex(u)) @ T_map_base
        offset = float(np.linalg.norm(T_u_base[:2, 3]))
        if u not in self._nearest or offset < self._nearest[u][0]:
            # a view the map holds well is not kept (only that it was nearest): the memory a
            # repeat needs grows with the vertices it saw poorly, ~35 kB each
            keep = pts if r.inliers < ADD_BELOW_INLIERS else None
            self._nearest[u] = (offset, keep, T_u_base)

    def new_experiences(self) -> list[NewExperience]:
        """The keyframes of the vertices whose nearest frame matched poorly (fewer than
        ``ADD_BELOW_INLIERS`` inliers, whichever keyframe gave them), of those the ones
        :func:`views_wanted` keeps."""
        out = []
        for u, (_, pts, T_u_base) in sorted(self._nearest.items()):
            if pts is None:
                continue
            T = T_u_base @ self.T_base_cam  # camera -> vertex frame
            xyz = pts.xyz @ T[:3, :3].T + T[:3, 3]
            out.append(NewExperience(u, Keyframe.from_points(pts, xyz), T_u_base))
        return views_wanted(out, self.fixed_at, lambda v: bool(self.held(v)))
