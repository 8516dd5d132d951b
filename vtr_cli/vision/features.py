"""ORB features of a rectified stereo pair, matched along rows and triangulated.

Each stereo point has its left-image position (px), ORB descriptor (32 bytes) and 3D position
in the left camera's optical frame (z forward, x right, y down; m).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from vtr_cli.logs.calib import StereoCalibration

MAX_ROW_ERROR_PX = 1.5
MIN_DISPARITY_PX = 1.0
MAX_DEPTH_M = 40.0
MAX_HAMMING = 50  # of 256 bits: a stereo match must look alike, not only be the best
BAND_PX = 16  # stereo matching compares only keypoints in the same band of rows
ORB_LEVELS = 4  # scale pyramid: 1.2^3 = 1.7x, for a repeat seen from nearer or farther
ORB_FAST_THRESHOLD = 20  # strong corners only: weak ones on smooth ground drift
FEATURES_PER_PIXEL = 1200 / (640 * 480)


@dataclass(frozen=True)
class StereoPoints:
    """Triangulated features of one stereo pair."""

    uv: np.ndarray  # N x 2 float32, left image
    desc: np.ndarray  # N x 32 uint8
    xyz: np.ndarray  # N x 3 float64, left camera optical frame

    def __len__(self) -> int:
        return int(self.uv.shape[0])


PATCH = 5  # half size of the 11x11 patch that refines disparity
_OFFSETS = np.arange(-2, 3, dtype=np.float32)


def refine_disparity(left: np.ndarray, right: np.ndarray, pl: np.ndarray, pr: np.ndarray
                     ) -> np.ndarray:
    """Sub-pixel correction (px) of each right x: the minimum, by a parabola through five
    one-pixel steps, of the zero-mean SSD between 11x11 patches sampled (bilinearly) around the
    left point and along the same row of the right image. Where the minimum is at the end of
    the search, the correction is 0 (the corner positions stand)."""
    n = pl.shape[0]
    g = np.arange(-PATCH, PATCH + 1, dtype=np.float32)
    size = g.size
    ly = (pl[:, 1, None, None] + g[None, :, None]) * np.ones((1, 1, size), np.float32)
    lx = (pl[:, 0, None, None] + g[None, None, :]) * np.ones((1, size, 1), np.float32)
    # maps laid out one patch per row: remap needs fewer than 32767 rows
    L = cv2.remap(left, lx.reshape(n, -1), ly.reshape(n, -1), cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_REPLICATE).reshape(n, 1, size, size).astype(np.float32)
    rx = (pr[:, 0, None, None, None] + _OFFSETS[None, :, None, None] + g[None, None, None, :]
          ) * np.ones((1, 1, size, 1), np.float32)
    ry = np.broadcast_to(ly[:, None], rx.shape)
    R = cv2.remap(right, rx.reshape(n * _OFFSETS.size, -1),
                  np.ascontiguousarray(ry).reshape(n * _OFFSETS.size, -1),
                  cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(
        n, _OFFSETS.size, size, size).astype(np.float32)
    L -= L.mean(axis=(2, 3), keepdims=True)
    R -= R.mean(axis=(2, 3), keepdims=True)
    ssd = ((L - R) ** 2).sum(axis=(2, 3))
    k = np.argmin(ssd, axis=1)
    inner = (k > 0) & (k < _OFFSETS.size - 1)
    kc = np.clip(k, 1, _OFFSETS.size - 2)
    rows = np.arange(n)
    a, b, c = ssd[rows, kc - 1], ssd[rows, kc], ssd[rows, kc + 1]
    denom = a - 2 * b + c
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(denom > 0, 0.5 * (a - c) / denom, 0.0)
    return np.where(inner, _OFFSETS[kc] + np.clip(frac, -0.5, 0.5), 0.0).astype(np.float32)


def points_ahead(pairs: Iterable[tuple], decode: Callable, cal: StereoCalibration,
                 workers: int = 2, depth: int = 4) -> Iterator[tuple[object, StereoPoints]]:
    """(frame, its StereoPoints) in order. Each encoded pair is decoded (``decode(*pair)``) and
    its points computed up to ``depth`` pairs ahead by ``workers`` threads, one pair each
    (OpenCV releases the GIL), so both cores work while the caller tracks the current frame.
    Pairs that ``decode`` gives as None (corrupt) are left out."""
    extractors = [StereoFeatures(cal, parallel=False) for _ in range(workers)]

    def work(i: int, pair: tuple):
        frame = decode(*pair)  # None: a corrupt pair the decoder skips
        return frame, None if frame is None else extractors[i % workers](frame.left, frame.right)

    def done(item: tuple) -> bool:
        return item[0] is not None

    queue: deque = deque()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for i, pair in enumerate(pairs):
            queue.append(pool.submit(work, i, pair))
            if len(queue) >= depth and done(item := queue.popleft().result()):
                yield item
        while queue:
            if done(item := queue.popleft().result()):
                yield item


class StereoFeatures:
    """Extracts and triangulates features with fixed settings (reused between frames)."""

    def __init__(self, cal: StereoCalibration, n_features: int | None = None,
                 parallel: bool = True):
        self.cal = cal
        if n_features is None:  # scale with the image: 1500 at 640x480
            n_features = int(np.clip(FEATURES_PER_PIXEL * cal.width * cal.height, 1000, 4000))
        # one detector per image: left and right are detected in parallel (OpenCV drops the GIL)
        self.orbs = [cv2.ORB_create(nfeatures=n_features, scaleFactor=1.2, nlevels=ORB_LEVELS,
                                    fastThreshold=ORB_FAST_THRESHOLD) for _ in range(2)]
        self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
        self.pool = ThreadPoolExecutor(max_workers=1) if parallel else None

    def detect(self, img: np.ndarray, which: int = 0) -> tuple[list, np.ndarray | None]:
        return self.orbs[which].detectAndCompute(img, None)

    def __call__(self, left: np.ndarray, right: np.ndarray) -> StereoPoints:
        if self.pool is not None:  # right in a second thread while this one does the left
            fr = self.pool.submit(self.detect, right, 1)
            kl, dl = self.detect(left, 0)
            kr, dr = fr.result()
        else:
            kl, dl = self.detect(left, 0)
            kr, dr = self.detect(right, 1)
        empty = StereoPoints(np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8),
                             np.zeros((0, 3)))
        if dl is None or dr is None or len(kl) < 8 or len(kr) < 8:
            return empty
        ptl = cv2.KeyPoint_convert(kl)
        ptr = cv2.KeyPoint_convert(kr)
        qi, ti = self._match_rows(ptl, dl, ptr, dr)
        if qi.size < 8:
            return empty
        pl, pr = ptl[qi], ptr[ti]
        ok = (np.abs(pl[:, 1] - pr[:, 1]) <= MAX_ROW_ERROR_PX) & (pl[:, 0] - pr[:, 0] >=
                                                                  MIN_DISPARITY_PX)
        if ok.sum() < 8:
            return empty
        qi, pl, pr = qi[ok], pl[ok], pr[ok]
        # no cornerSubPix: on the blob-like texture it pulled corners radially as the view
        # came nearer, which made the VO climb (0.3-0.45 m over 40 m); the disparity, what
        # depth is made of, is refined below by a search along the row instead
        d = pl[:, 0] - pr[:, 0] - refine_disparity(left, right, pl, pr)
        c = self.cal
        z = c.fx_px * c.baseline_m / np.maximum(d, 1e-6)
        good = (d >= MIN_DISPARITY_PX) & (z < MAX_DEPTH_M) & (np.abs(pl[:, 1] - pr[:, 1]) <= 1.0)
        pl, z, qi = pl[good], z[good], qi[good]
        xyz = np.column_stack([(pl[:, 0] - c.cx_px) * z / c.fx_px,
                               (pl[:, 1] - c.cy_px) * z / c.fy_px, z])
        return StereoPoints(pl.astype(np.float32), dl[qi], xyz)

    def _match_rows(self, ptl: np.ndarray, dl: np.ndarray, ptr: np.ndarray, dr: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Mutual best Hamming matches between left and right keypoints in the same row band
        (+- MAX_ROW_ERROR_PX around it): rectified pairs put a point on the same row."""
        band_l = (ptl[:, 1] // BAND_PX).astype(int)
        qs, ts = [], []
        for b in np.unique(band_l):
            li = np.flatnonzero(band_l == b)
            lo, hi = b * BAND_PX - MAX_ROW_ERROR_PX, (b + 1) * BAND_PX + MAX_ROW_ERROR_PX
            ri = np.flatnonzero((ptr[:, 1] >= lo) & (ptr[:, 1] < hi))
            if ri.size == 0:
                continue
            for m in self.matcher.match(dl[li], dr[ri]):
                if m.distance > MAX_HAMMING:
                    continue
                qs.append(li[m.queryIdx])
                ts.append(ri[m.trainIdx])
        return np.asarray(qs, dtype=int), np.asarray(ts, dtype=int)
