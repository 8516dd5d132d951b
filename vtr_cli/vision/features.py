"""ORB features of a rectified stereo pair, spread over the image, matched along rows and
triangulated.

Each stereo point has its left-image position (px), ORB descriptor (32 bytes), pyramid level,
keypoint size (px) and corner response, and its 3D position in the left camera's optical frame
(z forward, x right, y down; m).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from vtr_cli.errors import MapFormatError
from vtr_cli.logs.calib import StereoCalibration
from vtr_cli.vision import orb as orbk
from vtr_cli.vision.limits import MIN_DISPARITY_PX

MAX_ROW_ERROR_PX = 1.0  # at pyramid level 0; a level-l keypoint sits on a grid 1.2^l px coarser
MAX_HAMMING = 50  # of 256 bits: a stereo match must look alike, not only be the best
STEREO_RATIO = 0.9  # the best right candidate on the row must beat the second by this much
ORB_SCALE = 1.2
ORB_LEVELS = 4  # scale pyramid: 1.2^3 = 1.7x, for a repeat seen from nearer or farther
ORB_FAST_THRESHOLD = 20  # strong corners only: weak ones on smooth ground drift
FEATURES_PER_PIXEL = 1200 / (640 * 480)
BUCKET_PX = 64  # features are kept per cell of this size, so that they spread over the image


# map.json ``keyframes.keypoint_placement``: keypoints placed by the pyramid's geometry
# (level0_positions). Maps taught before it was written carry OpenCV's placement, x_l * 1.2^l,
# 0.1 / 0.22 / 0.36 px off at levels 1-3: they still read, and repeat warns
KEYPOINT_PLACEMENT = "pyramid-grid"


def placement_warning(keyframes: dict | None, where: object) -> str | None:
    """What to tell the user of a map whose keyframes (``map.json`` ``keyframes``, read from
    ``where``) were placed the old way, or None; a placement this vtr does not know is a
    MapFormatError."""
    if not keyframes:  # a map without keyframes: the localizer refuses it, naming the map
        return None
    placement = keyframes.get("keypoint_placement")
    if placement == KEYPOINT_PLACEMENT:
        return None
    if placement is not None:  # the map's text: its start only
        raise MapFormatError(f"{where}: keyframes.keypoint_placement {placement!r:.60} is not "
                             f"one this vtr reads ({KEYPOINT_PLACEMENT!r}); upgrade vtr or "
                             "teach the map again")
    return (f"{where}: the keyframes were taught before vtr placed ORB keypoints on the full "
            "image's pixel grid (pyramid levels 1-3 are 0.1-0.36 px off, up to 0.8 px at the "
            "far edge of wide images): teach the map again for the exact placement")


def level0_positions(pt: np.ndarray, level: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Keypoint positions (N x 2 float32, px) in the full image's pixel grid, from ORB's
    reported positions ``pt`` (N x 2 float32) and pyramid levels. OpenCV's ORB reports a
    level-l keypoint at ``x_l * 1.2^l``, but its pyramid is made by ``cv2.resize``, whose pixel
    centres map as ``x_0 = (x_l + 0.5) * W / W_l - 0.5`` with ``W_l = round(W / 1.2^l)``: the
    reported point lies 0.5 (1.2^l - 1) px up and left of the corner (0.36 px at level 3) and
    is scaled by ``1.2^l W_l / W`` about the image's corner
    (on KITTI's 1226 x 370 images by up to 0.11 %, 0.8 px at the far edge). Placed by the
    pyramid's geometry, the simulator's teach drift (exact truth) halved."""
    if pt.shape[0] == 0:
        return pt.reshape(0, 2).astype(np.float32)
    scale = orbk.level_scales(ORB_SCALE, ORB_LEVELS)
    out = np.empty_like(pt, dtype=np.float32)
    for axis, n in ((0, shape[1]), (1, shape[0])):
        n_l = np.rint(np.float32(n) * (np.float32(1) / scale))  # as ORB sizes its levels
        s, ratio = scale[level], (n / n_l)[level]
        out[:, axis] = (pt[:, axis] / s + 0.5) * ratio - 0.5
    return out


def descending_key(x: np.ndarray) -> np.ndarray:
    """Non-negative int64 keys (below 2^32) that sort float32 values from the largest to the
    smallest (equal values, 0.0 and -0.0 included, get equal keys)."""
    b = (np.negative(x, dtype=np.float32) + np.float32(0.0)).view(np.int32).astype(np.int64)
    return (b ^ ((b >> 31) & 0x7FFFFFFF)) + (1 << 31)


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Bit distances between the rows of two equally long N x 32 arrays of packed descriptors
    (as four 64-bit words a row: a quarter of the work of byte-wise counting)."""
    x = np.bitwise_xor(np.ascontiguousarray(a).view(np.uint64),
                       np.ascontiguousarray(b).view(np.uint64))
    # the four words' counts (at most 64 each) are a row's four bytes: summed as one 32-bit
    # word, bytes pairwise then halves (two thirds of the time of a sum along the rows)
    v = np.bitwise_count(x).view(np.uint32).reshape(-1)
    v = (v & 0x00FF00FF) + ((v >> 8) & 0x00FF00FF)
    return ((v & 0xFFFF) + (v >> 16)).astype(np.int32)


def expand_ranges(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (i, j) with lo[i] <= j < hi[i], as two arrays: the candidate pairs between queries
    and the slices of a sorted array that searchsorted found for them."""
    counts = np.maximum(hi - lo, 0)
    qi = np.repeat(np.arange(lo.size), counts)
    before = np.zeros(lo.size, np.int64)  # the candidates of the queries before each
    np.cumsum(counts[:-1], out=before[1:])
    return qi, np.arange(qi.size) + np.repeat(lo - before, counts)


def run_starts(x: np.ndarray) -> np.ndarray:
    """Where each run of equal values of ``x`` (sorted, 1-D, not empty) begins (bool)."""
    out = np.empty(x.size, bool)
    out[0] = True
    np.not_equal(x[1:], x[:-1], out=out[1:])
    return out


def _order(major: np.ndarray, minor: np.ndarray) -> np.ndarray:
    """Indices sorting by ``major`` (non-negative integers), then ``minor`` (non-negative
    integers below 2^20, e.g. Hamming distances; other values by a slower lexsort)."""
    if minor.dtype.kind in "iu" and (minor.size == 0 or int(minor.max()) < 1 << 20):
        return np.argsort((major.astype(np.int64) << 20) | minor.astype(np.int64))
    return np.lexsort((minor, major))


def unique_matches(qi: np.ndarray, ti: np.ndarray, dist: np.ndarray, max_dist: float = np.inf,
                   ratio: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """From candidate pairs (query qi, target ti, distance), each query's best target when it
    is within ``max_dist`` and (unless ``ratio`` is None) beats the query's second-best target
    by ``ratio``; then each target keeps only its closest query (no two features on one
    point)."""
    if qi.size == 0:
        return qi, ti
    order = _order(qi, dist)
    qi, ti, dist = qi[order], ti[order], dist[order]
    first = np.flatnonzero(run_starts(qi))
    second = first + 1
    has2 = np.append(first[1:], qi.size) > second
    d2 = np.full(first.size, np.inf)
    d2[has2] = dist[second[has2]]
    keep = dist[first] <= max_dist
    if ratio is not None:
        keep &= dist[first] < ratio * d2
    q, t, d = qi[first][keep], ti[first][keep], dist[first][keep]
    if q.size == 0:
        return q, t
    order = _order(t, d)
    q, t = q[order], t[order]
    lead = run_starts(t)
    return q[lead], t[lead]


@dataclass(frozen=True)
class Keypoints:
    """One image's chosen ORB keypoints, level-ordered, as arrays (no cv2.KeyPoint objects:
    building them was most of the orientation stage's time)."""

    xy: np.ndarray  # N x 2 int32: the corner's pixel in its pyramid level
    level: np.ndarray  # N uint8: pyramid level
    response: np.ndarray  # N float32: Harris response, as ORB scales it
    angle: np.ndarray  # N float32: intensity-centroid angle (degrees), as ORB gives it

    def __len__(self) -> int:
        return int(self.level.size)


@dataclass(frozen=True)
class StereoPoints:
    """Triangulated features of one stereo pair."""

    uv: np.ndarray  # N x 2 float32, left image
    desc: np.ndarray  # N x 32 uint8
    xyz: np.ndarray  # N x 3 float64, left camera optical frame
    level: np.ndarray  # N uint8: ORB pyramid level (position uncertainty ~ 1.2^level px)
    size: np.ndarray  # N float32: keypoint diameter (px)
    response: np.ndarray  # N float32: corner (Harris) response

    def __len__(self) -> int:
        return int(self.uv.shape[0])

    def subset(self, idx: np.ndarray) -> StereoPoints:
        return StereoPoints(self.uv[idx], self.desc[idx], self.xyz[idx], self.level[idx],
                            self.size[idx], self.response[idx])

    @staticmethod
    def empty() -> StereoPoints:
        return StereoPoints(np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8),
                            np.zeros((0, 3)), np.zeros(0, np.uint8), np.zeros(0, np.float32),
                            np.zeros(0, np.float32))


def at_disparity_offset(xyz: np.ndarray, fb: float, delta_px: float) -> np.ndarray:
    """Stereo positions (m, camera frame; ``fb`` = fx times baseline, px m) moved along their
    rays to the depth a disparity offset ``delta_px`` larger than theirs gives, z' = fb /
    (fb / z + delta), the corrected disparity at least half MIN_DISPARITY_PX (a finite depth
    under any offset within the VO's bound); ``xyz`` itself when delta is 0."""
    if delta_px == 0.0 or len(xyz) == 0:
        return xyz
    d = fb / xyz[:, 2:]
    return xyz * (d / np.maximum(d + delta_px, 0.5 * MIN_DISPARITY_PX))


PATCH = 5  # half size of the 11x11 patch that refines disparity
_OFFSETS = np.arange(-2, 3, dtype=np.float32)


@orbk.kernel
def _patch_maps(pl, pr, g, w, lx, ly, sx, sy):  # pragma: no cover - numba-compiled
    # remap's maps, one patch a row: the left patch (x + g[c], y + g[r]) at lx, ly; the
    # right image along the left row over the whole search (x_r + w[c], y + g[r]) at sx, sy
    # (float32 sums, as numpy's broadcast of the same arrays)
    size, ws = g.size, w.size
    for i in range(pl.shape[0]):
        for r in range(size):
            y = pl[i, 1] + g[r]
            for c in range(size):
                lx[i, r * size + c] = pl[i, 0] + g[c]
                ly[i, r * size + c] = y
            for c in range(ws):
                sx[i, r * ws + c] = pr[i, 0] + w[c]
                sy[i, r * ws + c] = y


@orbk.kernel
def _refined(L, S, size, offsets, corr, found):  # pragma: no cover - numba-compiled
    # the zero-mean SSD of each offset as sum(d^2) - sum(d)^2 / N, d = L - R: integer sums of
    # the 8-bit samples (exact), then in float64; the parabola through the minimum's
    # neighbours, in float64 as numpy would compute it
    nn = size * size
    ws = S.shape[1] // size
    n_off = offsets.size
    ssd = np.empty(n_off)
    for i in range(L.shape[0]):
        for k in range(n_off):
            s1 = np.int32(0)
            s2 = np.int32(0)
            for r in range(size):
                for c in range(size):
                    d = np.int32(L[i, r * size + c]) - np.int32(S[i, r * ws + c + k])
                    s1 += d
                    s2 += d * d
            ssd[k] = (np.float64(nn) * np.float64(s2) - np.float64(s1) * np.float64(s1)) / nn
        k = 0  # the first minimum, as argmin
        for j in range(1, n_off):
            if ssd[j] < ssd[k]:
                k = j
        kc = min(max(k, 1), n_off - 2)
        a, b, c = ssd[kc - 1], ssd[kc], ssd[kc + 1]
        denom = a - 2 * b + c
        found[i] = 0 < k < n_off - 1 and denom > 0
        corr[i] = 0.0
        if found[i]:
            frac = min(max(0.5 * (a - c) / denom, -0.5), 0.5)
            corr[i] = np.float32(np.float64(offsets[kc]) + frac)


def refine_disparity(left: np.ndarray, right: np.ndarray, pl: np.ndarray, pr: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel correction (px) of each right x, and whether it was found: the minimum, by a
    parabola through five one-pixel steps, of the zero-mean SSD between 11x11 patches sampled
    (bilinearly) around the left point and along the same row of the right image. A minimum
    at the end of the search is not a minimum (the match lies outside it, or the patch has no
    texture along the row): such points are not found, and the caller drops them. The images
    are 8-bit (the kernel sums their samples as integers)."""
    if left.dtype != np.uint8 or right.dtype != np.uint8:
        raise ValueError(f"refinement needs 8-bit images, not {left.dtype} and {right.dtype}")
    n = pl.shape[0]
    if pl.shape != (n, 2) or pr.shape != (n, 2):  # the kernels read these without bounds checks
        raise ValueError(f"refinement needs two N x 2 point lists, not {pl.shape} and {pr.shape}")
    if n == 0:  # remap refuses empty maps
        return np.zeros(0, np.float32), np.zeros(0, bool)
    g = np.arange(-PATCH, PATCH + 1, dtype=np.float32)
    size = g.size
    # the right image is sampled once per patch row over the whole search (size + 4 columns):
    # the five windows are views of it
    w = np.arange(-PATCH + _OFFSETS[0], PATCH + _OFFSETS[-1] + 1, dtype=np.float32)
    # maps laid out one patch per row: remap needs fewer than 32767 rows
    lx, ly = np.empty((2, n, size * size), np.float32)
    sx, sy = np.empty((2, n, size * w.size), np.float32)
    _patch_maps(np.ascontiguousarray(pl, np.float32), np.ascontiguousarray(pr, np.float32),
                g, w, lx, ly, sx, sy)
    corr, found = np.empty(n, np.float32), np.empty(n, np.bool_)
    _refined(cv2.remap(left, lx, ly, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
             cv2.remap(right, sx, sy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
             size, _OFFSETS, corr, found)
    return corr, found


def points_ahead(pairs: Iterable[tuple], decode: Callable, cal: StereoCalibration,
                 workers: int = 2, depth: int = 4) -> Iterator[tuple[object, StereoPoints]]:
    """(frame, its StereoPoints) in order. Each encoded pair is decoded (``decode(*pair)``) and
    its points computed up to ``depth`` pairs ahead by ``workers`` threads (OpenCV releases
    the GIL), so both cores work while the caller tracks the current frame. Each thread has
    its own extractor (an ORB detector is not safe to share between threads). Pairs that
    ``decode`` gives as None (corrupt) are left out."""
    import threading

    local = threading.local()

    def work(pair: tuple):
        frame = decode(*pair)  # None: a corrupt pair the decoder skips
        if frame is None:
            return frame, None
        if not hasattr(local, "extractor"):
            local.extractor = StereoFeatures(cal, parallel=False)
        return frame, local.extractor(frame.left, frame.right)

    def done(item: tuple) -> bool:
        return item[0] is not None

    queue: deque = deque()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for pair in pairs:
            queue.append(pool.submit(work, pair))
            if len(queue) >= depth and done(item := queue.popleft().result()):
                yield item
        while queue:
            if done(item := queue.popleft().result()):
                yield item


class StereoFeatures:
    """Extracts and triangulates features with fixed settings (reused between frames)."""

    def __init__(self, cal: StereoCalibration, n_features: int | None = None,
                 parallel: bool = True, timed: bool = False):
        self.cal = cal
        # CPU seconds spent in each stage (corners, grid, orientation, describe, row
        # matching, refinement), summed over the calls, when ``timed`` (the benchmark's
        # breakdown, on one thread: the process's CPU time, OpenCV's own threads included);
        # else None
        self.stage_s: dict[str, float] | None = {} if timed else None
        if n_features is None:  # scale with the image: 1200 at 640x480
            n_features = int(np.clip(FEATURES_PER_PIXEL * cal.width * cal.height, 1000, 4000))
        self.n_features = n_features
        # one FAST detector per image: left and right are detected in parallel (OpenCV and
        # the kernels drop the GIL)
        self.fasts = [cv2.FastFeatureDetector_create(ORB_FAST_THRESHOLD, True)
                      for _ in range(2)]
        self.scales = orbk.level_scales(ORB_SCALE, ORB_LEVELS)
        self.pool = ThreadPoolExecutor(max_workers=1) if parallel else None
        self.cells_x = max(1, round(cal.width / BUCKET_PX))
        self.cells_y = max(1, round(cal.height / BUCKET_PX))

    def detect(self, img: np.ndarray, which: int = 0) -> tuple[list, np.ndarray | None]:
        """``keypoints``' choice as cv2.KeyPoints (as ORB makes them: position a level's pixel
        times its scale, size 31 px times the scale, angle, Harris response, octave the
        level) and their descriptors: to compare with OpenCV's ORB; the pipeline itself keeps
        to arrays."""
        kp, desc = self.keypoints(img, which)
        if kp is None:
            return [], None
        pt = self._reported(kp.xy, kp.level)
        kps = []
        for lv in range(ORB_LEVELS):
            at = kp.level == lv
            if at.any():
                kps.extend(cv2.KeyPoint_convert(
                    pt[at], float(np.float32(orbk.PATCH_PX) * self.scales[lv]), 0.0, lv))
        for k, a, r in zip(kps, kp.angle.tolist(), kp.response.tolist(), strict=True):
            k.angle, k.response = a, r
        return kps, desc

    def keypoints(self, img: np.ndarray, which: int = 0) -> tuple[Keypoints | None,
                                                                 np.ndarray | None]:
        """ORB keypoints and descriptors of one 8-bit image, at most ``n_features``, spread over
        a grid of cells: each cell keeps its strongest corners up to an equal share, and what
        cells with few corners leave over goes to the strongest of the rest. The candidates are
        every FAST corner of every pyramid level with its Harris response, as ORB finds them
        (vision/orb.py): no budget of ORB's, spent on the strongest corners before the grid
        chooses, for sunlit walls (3x the ground's corner response, exp1 at 17:00) to take
        (at twice the features kept, 45 of 2,400 keypoints were on the ground and
        relocalization against an 11:00 map failed). Only the chosen are oriented and
        described: ORB orients every corner it detects."""
        if img.dtype != np.uint8 or img.ndim != 2:
            raise ValueError(f"features need an 8-bit gray image, not {img.dtype} {img.shape}")
        img = np.ascontiguousarray(img)
        pyr, xy, level, response = self._timed("corners", self._corners, img, which)
        if level.size > self.n_features:
            chosen = self._timed("grid", self._spread, self._reported(xy, level), response,
                                 img.shape)
            xy, level, response = xy[chosen], level[chosen], response[chosen]
        if not level.size:
            return None, None
        angle = self._timed("orientation", self._oriented, pyr, xy, level)
        return (Keypoints(xy, level, response, angle),
                self._timed("describe", self._described, pyr, xy, level, angle))

    def _corners(self, img: np.ndarray, which: int) -> tuple[list, np.ndarray, np.ndarray,
                                                              np.ndarray]:
        """ORB's pyramid of ``img``, and its candidates: each level's FAST corners (N x 2 int32
        in the level's pixels, levels in order), their levels (uint8) and Harris responses."""
        pyr = orbk.pyramid(img, ORB_SCALE, ORB_LEVELS)
        xy = [orbk.corners(self.fasts[which], p) for p in pyr]
        response = [orbk.harris_responses(p, c) for p, c in zip(pyr, xy, strict=True)]
        level = np.repeat(np.arange(len(xy), dtype=np.uint8), [len(c) for c in xy])
        return pyr, np.concatenate(xy), level, np.concatenate(response)

    def _reported(self, xy: np.ndarray, level: np.ndarray) -> np.ndarray:
        """Positions (N x 2 float32) as ORB reports them, a level's pixel times its scale."""
        return xy.astype(np.float32) * self.scales[level, None]

    @staticmethod
    def _oriented(pyr: list, xy: np.ndarray, level: np.ndarray) -> np.ndarray:
        """ORB's angles (degrees, float32) of level-ordered corners (each level's pixel)."""
        bounds = np.searchsorted(level, np.arange(len(pyr) + 1))
        return np.concatenate([orbk.ic_angles(p, xy[lo:hi])
                               for p, lo, hi in zip(pyr, bounds[:-1], bounds[1:], strict=True)
                               if hi > lo])

    @staticmethod
    def _described(pyr: list, xy: np.ndarray, level: np.ndarray, angle: np.ndarray
                   ) -> np.ndarray:
        """ORB's descriptors (N x 32 uint8) of level-ordered keypoints (each level's pixel,
        angle in degrees) on ``pyr``, the pyramid they were detected on, each level blurred
        as ORB blurs it: what ``cv2.ORB.compute`` gives for their KeyPoints, without its
        rebuilding the pyramid."""
        bounds = np.searchsorted(level, np.arange(len(pyr) + 1))
        return np.concatenate([
            orbk.descriptors(orbk.blurred(p), xy[lo:hi], angle[lo:hi])
            for p, lo, hi in zip(pyr, bounds[:-1], bounds[1:], strict=True) if hi > lo])

    def _timed(self, stage: str, fn: Callable, *args):
        """``fn(*args)``, its CPU time added to ``stage_s[stage]`` when timed."""
        if self.stage_s is None:
            return fn(*args)
        t0 = time.process_time()
        out = fn(*args)
        self.stage_s[stage] = self.stage_s.get(stage, 0.0) + time.process_time() - t0
        return out

    def _spread(self, pt: np.ndarray, response: np.ndarray, shape: tuple[int, ...]
                ) -> np.ndarray:
        """Indices (ascending) of the ``n_features`` keypoints chosen per grid cell (see
        ``detect``) from their positions (N x 2 px) and responses (N float32): by cell, then
        response (strongest first), then detection order, as one integer key (an unstable
        sort of unique keys is the stable sort's order at a sixth of its time)."""
        n = len(response)
        cx = np.minimum((pt[:, 0] * self.cells_x / shape[1]).astype(int), self.cells_x - 1)
        cy = np.minimum((pt[:, 1] * self.cells_y / shape[0]).astype(int), self.cells_y - 1)
        cell = cy * self.cells_x + cx
        weaker = descending_key(response)
        index = np.arange(n, dtype=np.int64)
        bits = max(1, int(n - 1).bit_length())
        if (self.cells_x * self.cells_y).bit_length() + 32 + bits < 63:
            order = np.argsort((cell.astype(np.int64) << (32 + bits)) | (weaker << bits) | index)
        else:  # a grid too large for one int64 key: the same order, slower
            order = np.lexsort((index, weaker, cell))
        sorted_cell = cell[order]
        # where each keypoint's cell begins in the sorted order (a quarter of searchsorted's
        # time): the rank within the cell is the distance from there
        start = np.maximum.accumulate(
            np.where(run_starts(sorted_cell), index, 0))
        rank = np.empty(n, np.int64)
        rank[order] = index - start
        share = self.n_features // (self.cells_x * self.cells_y)
        # each cell's first ``share``, then the strongest of the rest (ties in detection
        # order) up to n_features
        first = rank < share
        rest = np.flatnonzero(~first)
        room = self.n_features - int(first.sum())
        if room < rest.size:
            key = (weaker[rest] << bits) | rest
            rest = rest[np.argpartition(key, room)[:room]] if room > 0 else rest[:0]
        return np.sort(np.concatenate([np.flatnonzero(first), rest]))

    def __call__(self, left: np.ndarray, right: np.ndarray) -> StereoPoints:
        if self.pool is not None:  # right in a second thread while this one does the left
            fr = self.pool.submit(self.keypoints, right, 1)
            kl, dl = self.keypoints(left, 0)
            kr, dr = fr.result()
        else:
            kl, dl = self.keypoints(left, 0)
            kr, dr = self.keypoints(right, 1)
        if kl is None or kr is None or len(kl) < 8 or len(kr) < 8:
            return StereoPoints.empty()
        lvl, lvr = kl.level, kr.level
        ptl = level0_positions(self._reported(kl.xy, lvl), lvl, left.shape)
        ptr = level0_positions(self._reported(kr.xy, lvr), lvr, right.shape)
        qi, ti = self._timed("row matching", match_rows, ptl, dl, lvl, ptr, dr, lvr,
                             self.cal.disparity_shift_px)
        if qi.size < 8:
            return StereoPoints.empty()
        pl, pr = ptl[qi], ptr[ti]
        # no cornerSubPix: on the blob-like texture it pulled corners radially as the view
        # came nearer, which made the VO climb (0.3-0.45 m over 40 m); the disparity, what
        # depth is made of, is refined below by a search along the row instead
        corr, found = self._timed("refinement", refine_disparity, left, right, pl, pr)
        c = self.cal
        d = pl[:, 0] - pr[:, 0] - corr - c.disparity_shift_px  # the principal points' share
        good = found & (d >= MIN_DISPARITY_PX)
        pl, d, qi = pl[good], d[good], qi[good]
        z = c.fx_px * c.baseline_m / d
        xyz = np.column_stack([(pl[:, 0] - c.cx_px) * z / c.fx_px,
                               (pl[:, 1] - c.cy_px) * z / c.fy_px, z])
        size = np.float32(orbk.PATCH_PX) * self.scales[lvl[qi]]  # as ORB sizes a keypoint
        return StereoPoints(pl.astype(np.float32), dl[qi], xyz, lvl[qi], size,
                            kl.response[qi])


def match_rows(ptl: np.ndarray, dl: np.ndarray, lvl: np.ndarray, ptr: np.ndarray,
               dr: np.ndarray, lvr: np.ndarray, shift_px: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray]:
    """Stereo matches (left index, right index) on a rectified pair: a right candidate lies on
    the left keypoint's row (within MAX_ROW_ERROR_PX scaled by the coarser keypoint's pyramid
    grid), left of it by a disparity >= MIN_DISPARITY_PX (x_left - x_right - ``shift_px``, the
    pair's ``StereoCalibration.disparity_shift_px``) and at most one pyramid level away; the
    best candidate by Hamming distance is taken when it is within MAX_HAMMING and clearly
    better than the second (STEREO_RATIO), and each right keypoint serves one left one."""
    # a pair's tolerance is its coarser keypoint's and levels differ by one at most: each left
    # keypoint searches the band of the level above its own
    top = int(max(lvl.max(), lvr.max()))
    tol_of = (MAX_ROW_ERROR_PX * ORB_SCALE ** np.arange(top + 1.0)).astype(np.float32)
    band = tol_of[np.minimum(lvl.astype(np.intp) + 1, top)]
    order = np.argsort(ptr[:, 1], kind="stable")
    xr, yr, lr = ptr[order, 0], ptr[order, 1], lvr[order].astype(np.int8)  # sorted by row
    xl, yl, ll = ptl[:, 0].copy(), ptl[:, 1].copy(), lvl.astype(np.int8)
    lo = np.searchsorted(yr, yl - band, side="left")
    hi = np.searchsorted(yr, yl + band, side="right")
    qi, j = expand_ranges(lo, hi)
    lq, lt = ll[qi], lr[j]
    ok = ((np.abs(yl[qi] - yr[j]) <= tol_of[np.maximum(lq, lt)])
          & (xl[qi] - xr[j] - shift_px >= MIN_DISPARITY_PX)
          & (np.abs(lq - lt) <= 1))
    qi, ti = qi[ok], order[j[ok]]
    return unique_matches(qi, ti, hamming(dl[qi], dr[ti]), MAX_HAMMING, STEREO_RATIO)
