"""Sliding-window bundle adjustment of stereo VO: the poses of the last few tracked frames and
the landmarks they share, refined together.

Each landmark is observed in a frame as its left-image position and its right-image column (the
left column minus the disparity), so that depth is weighed as stereo measures it (a far point's
depth is uncertain, its bearing is not) instead of fixing the depth one frame triangulated.
Residuals are in pixels over the keypoint's pyramid grid (1.2^level), with a Huber loss: a
mismatch that slipped through the inlier gate pulls linearly, not quadratically. The oldest frame
of the window is held fixed (the gauge; stereo fixes the scale). Solved with scipy's
``least_squares`` (trust region, LSMR on the sparse Jacobian given analytically), a few
iterations per frame over a window of ``WINDOW`` frames: the cost per frame is bounded whatever
the route's length.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

WINDOW = 5  # frames refined together (the oldest held fixed)
HUBER_PX = 1.0  # in units of the keypoint's pyramid grid
MAX_ITERATIONS = 8  # trust-region steps a frame: the window starts near its optimum
ORB_SCALE = 1.2
FREE_OFFSET = True


@dataclass(eq=False)
class WindowFrame:
    """One tracked frame of the window: its pose, stereo observations and landmark ids."""

    T_world_cam: np.ndarray
    uv: np.ndarray  # N x 2 left image (px)
    disparity: np.ndarray  # N (px)
    level: np.ndarray  # N pyramid levels
    track: np.ndarray  # N landmark ids (-1: seen in no other frame yet)


def _rodrigues(rvec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation matrix and its derivatives: dR[i] = dR/d rvec_i (3 x 3 x 3)."""
    R, J = cv2.Rodrigues(rvec.reshape(3, 1))
    return R, J.reshape(3, 3, 3)  # OpenCV: 3 x 9, row i = dR/dr_i row-major


class SlidingWindow:
    """The last ``size`` tracked frames and the landmarks they share (by track id)."""

    def __init__(self, fx: float, fy: float, cx: float, cy: float, baseline_m: float,
                 size: int = WINDOW):
        self.fx, self.fy, self.cx, self.cy, self.b = fx, fy, cx, cy, baseline_m
        self.size = size
        self.frames: list[WindowFrame] = []
        self._next_track = 0
        self.offset_px = 0.0
        self.offsets = []

    def add(self, frame: WindowFrame, ref: WindowFrame | None, ri: np.ndarray,
            ci: np.ndarray) -> None:
        """Append a frame whose points ``ci`` matched points ``ri`` of ``ref`` (a frame of the
        window): the matched points share the reference's landmark ids."""
        if ref is not None and ref in self.frames and ri.size:
            fresh = ri[ref.track[ri] < 0]
            ref.track[fresh] = np.arange(self._next_track, self._next_track + fresh.size)
            self._next_track += fresh.size
            frame.track[ci] = ref.track[ri]
        self.frames.append(frame)
        if len(self.frames) > self.size:
            self.frames.pop(0)

    def optimize(self) -> dict[int, np.ndarray] | None:
        """Refine the window's poses (all but the oldest) and shared landmarks in place; the
        landmarks' world positions by id, or None when there is nothing to refine."""
        frames = self.frames
        if len(frames) < 2:
            return None
        ids = np.concatenate([f.track for f in frames])
        seen, counts = np.unique(ids[ids >= 0], return_counts=True)
        shared = seen[counts >= 2]
        if shared.size < 10:
            return None
        lm_index = {int(t): k for k, t in enumerate(shared)}
        obs_f, obs_l, uv, disp, sigma = [], [], [], [], []
        X0 = np.zeros((shared.size, 3))
        got = np.zeros(shared.size, bool)
        for fi, f in enumerate(frames):
            sel = np.flatnonzero(np.isin(f.track, shared))
            if sel.size == 0:
                continue
            li = np.array([lm_index[int(t)] for t in f.track[sel]])
            obs_f.append(np.full(sel.size, fi))
            obs_l.append(li)
            uv.append(f.uv[sel])
            disp.append(f.disparity[sel])
            sigma.append(ORB_SCALE ** f.level[sel].astype(np.float64))
            # initial landmark: triangulated in the first frame that sees it
            new = ~got[li]
            if new.any():
                z = self.fx * self.b / f.disparity[sel][new]
                xyz = np.column_stack([(f.uv[sel][new, 0] - self.cx) * z / self.fx,
                                       (f.uv[sel][new, 1] - self.cy) * z / self.fy, z])
                T = f.T_world_cam
                X0[li[new]] = xyz @ T[:3, :3].T + T[:3, 3]
                got[li[new]] = True
        obs_f, obs_l = np.concatenate(obs_f), np.concatenate(obs_l)
        uv, disp = np.concatenate(uv).astype(np.float64), np.concatenate(disp).astype(np.float64)
        w = 1.0 / np.concatenate(sigma)
        meas = np.concatenate([uv[:, 0], uv[:, 1], uv[:, 0] - disp])
        n_pose = len(frames) - 1  # frame 0 fixed
        T_cw0 = [np.linalg.inv(f.T_world_cam) for f in frames]
        x0 = np.concatenate([np.zeros(6 * n_pose), X0.ravel(), [self.offset_px]])
        problem = _Problem(self, T_cw0, obs_f, obs_l, meas, w, n_pose, shared.size)
        sol = least_squares(problem.residuals, x0, jac=problem.jacobian, method="trf",
                            loss="huber", f_scale=HUBER_PX, tr_solver="lsmr",
                            max_nfev=MAX_ITERATIONS, x_scale="jac")
        for fi in range(1, len(frames)):
            R, t = problem.pose(sol.x, fi)
            T_cw = np.eye(4)
            T_cw[:3, :3], T_cw[:3, 3] = R, t
            frames[fi].T_world_cam = np.linalg.inv(T_cw)
        X = sol.x[6 * n_pose:-1].reshape(-1, 3)
        if FREE_OFFSET:
            self.offset_px = float(sol.x[-1])
            self.offsets.append(self.offset_px)
        return {int(t): X[k] for k, t in enumerate(shared)}


class _Problem:
    """Residuals and their sparse Jacobian for one window: per observation the left u, v and
    right u, each over the keypoint's pyramid grid. Pose k > 0 is a rotation vector and
    translation applied on the left of its initial T_cam_world."""

    def __init__(self, win: SlidingWindow, T_cw0, obs_f, obs_l, meas, w, n_pose, n_lm):
        self.win, self.T_cw0 = win, T_cw0
        self.obs_f, self.obs_l, self.meas = obs_f, obs_l, meas
        self.w3 = np.concatenate([w, w, w])
        self.n_pose, self.n_lm = n_pose, n_lm
        n = obs_f.size
        # Jacobian layout: 3 rows an observation (u, v, u_right), each with 6 pose columns
        # (none for the fixed frame) and 3 landmark columns
        moving = obs_f > 0
        self._rows, self._cols = [], []
        for r in range(3):
            rows = r * n + np.arange(n)
            pc = 6 * (obs_f[:, None] - 1) + np.arange(6)[None, :]
            self._rows.append(np.repeat(rows[moving], 6))
            self._cols.append(pc[moving].ravel())
            lc = 6 * n_pose + 3 * obs_l[:, None] + np.arange(3)[None, :]
            self._rows.append(np.repeat(rows, 3))
            self._cols.append(lc.ravel())
        self.rows, self.cols = np.concatenate(self._rows), np.concatenate(self._cols)
        self.shape = (3 * n, 6 * n_pose + 3 * n_lm + 1)

    def pose(self, x: np.ndarray, fi: int) -> tuple[np.ndarray, np.ndarray]:
        """R, t of frame ``fi``'s T_cam_world at parameters ``x``."""
        T0 = self.T_cw0[fi]
        if fi == 0:
            return T0[:3, :3], T0[:3, 3]
        p = x[6 * (fi - 1):6 * fi]
        dR = _rodrigues(p[:3])[0]
        return dR @ T0[:3, :3], dR @ T0[:3, 3] + p[3:]

    def _camera_points(self, x: np.ndarray):
        X = x[6 * self.n_pose:-1].reshape(-1, 3)[self.obs_l]
        P = np.empty_like(X)
        for fi in range(self.n_pose + 1):
            s = self.obs_f == fi
            R, t = self.pose(x, fi)
            P[s] = X[s] @ R.T + t
        return X, P

    def residuals(self, x: np.ndarray) -> np.ndarray:
        win = self.win
        _, P = self._camera_points(x)
        z = P[:, 2]
        u = win.fx * P[:, 0] / z + win.cx
        v = win.fy * P[:, 1] / z + win.cy
        ur = win.fx * (P[:, 0] - win.b) / z + win.cx + x[-1]
        return (np.concatenate([u, v, ur]) - self.meas) * self.w3

    def jacobian(self, x: np.ndarray) -> csr_matrix:
        win = self.win
        X, P = self._camera_points(x)
        n = P.shape[0]
        z, iz = P[:, 2], 1.0 / P[:, 2]
        # d(u, v, ur)/dP, each n x 3
        du = np.column_stack([win.fx * iz, np.zeros(n), -win.fx * P[:, 0] * iz ** 2])
        dv = np.column_stack([np.zeros(n), win.fy * iz, -win.fy * P[:, 1] * iz ** 2])
        dur = np.column_stack([win.fx * iz, np.zeros(n), -win.fx * (P[:, 0] - win.b) / z ** 2])
        # dP/d(rvec_i) = dR_i @ (R0 X + t0) for the left-applied rotation; dP/dt = I;
        # dP/dX = R
        dP_dr = np.zeros((n, 3, 3))  # [obs, P component, r_i]
        R_of = np.zeros((n, 3, 3))
        for fi in range(self.n_pose + 1):
            s = self.obs_f == fi
            T0 = self.T_cw0[fi]
            if fi == 0:
                R_of[s] = T0[:3, :3]
                continue
            p = x[6 * (fi - 1):6 * fi]
            dR, dRi = _rodrigues(p[:3])
            q = X[s] @ T0[:3, :3].T + T0[:3, 3]
            for i in range(3):
                dP_dr[s, :, i] = q @ dRi[i].T
            R_of[s] = dR @ T0[:3, :3]
        moving = self.obs_f > 0
        vals = []
        for d in (du, dv, dur):
            pose_part = np.concatenate([np.einsum("nk,nki->ni", d, dP_dr), d], axis=1)
            vals.append((pose_part[moving] * self.w3[:n][moving, None]).ravel())
            vals.append((np.einsum("nk,nkj->nj", d, R_of) * self.w3[:n, None]).ravel())
        rows = np.concatenate([self.rows, 2 * n + np.arange(n)])
        cols = np.concatenate([self.cols, np.full(n, self.shape[1] - 1)])
        vals.append(self.w3[:n] * (1.0 if FREE_OFFSET else 0.0))
        return csr_matrix((np.concatenate(vals), (rows, cols)), shape=self.shape)
