"""ORB's detection stages, written to give OpenCV's ORB's own numbers (its ``orb.cpp``), so that
the grid can choose among every corner before the costly orientation and description: the
scale pyramid (each level ``cv2.resize``d, INTER_LINEAR_EXACT, from the one above), FAST
corners (threshold, non-maximum suppression) of each level away from the 31 px edge, their
Harris responses (7 x 7 block, k = 0.04, ORB's scaling) and, for the keypoints kept, the
intensity-centroid angle over ORB's radius-15 disc with OpenCV's ``fastAtan2`` polynomial, and
their rBRIEF descriptors on the same pyramid, blurred as ORB blurs it (``cv2.ORB.compute``
would build and blur the pyramid again).

The Harris, angle and descriptor loops run over thousands of corners a frame: they are numba
kernels, compiled on first use (about 1 s) and cached beside this file, or in the user's cache
directory when the package's is not writable (a cached load takes about 0.25 s); where neither
is writable they are compiled in each process. Only features.py imports this module (its
disparity refinement is a ``kernel`` too).
"""

from __future__ import annotations

import math

import cv2
import numba
import numpy as np

EDGE_PX = 31  # ORB's edgeThreshold: corners nearer a level's edge are dropped
PATCH_PX = 31  # ORB's patchSize: the keypoint size at level 0, and the angle's disc diameter
HARRIS_BLOCK = 7
HARRIS_K = np.float32(0.04)
# ORB's scaling of the Harris sums: 1 / (4 * block * 255), to the fourth power, in float32
_S = np.float32(1.0) / np.float32(4 * HARRIS_BLOCK * 255.0)
HARRIS_SCALE = np.float32(np.float32(np.float32(_S * _S) * _S) * _S)
_HALF = PATCH_PX // 2

# OpenCV's fastAtan2 (degrees): a 7th-order polynomial in min / max of |y|, |x|, in float32,
# its coefficients scaled by (float)(180 / pi); about 0.01 deg from the true angle
_DEG = np.float32(180.0 / math.pi)
_P1 = np.float32(np.float32(0.9997878412794807) * _DEG)
_P3 = np.float32(np.float32(-0.3258083974640975) * _DEG)
_P5 = np.float32(np.float32(0.1555786518463281) * _DEG)
_P7 = np.float32(np.float32(-0.04432655554792128) * _DEG)
_EPS = np.float32(np.finfo(np.float64).eps)  # (float)DBL_EPSILON
_F90, _F180, _F360 = np.float32(90.0), np.float32(180.0), np.float32(360.0)


def _disc_rows(half: int) -> np.ndarray:
    """ORB's ``umax``: the half width of each row v = 0..half of its circular patch, made
    symmetric under swapping rows and columns (as orb.cpp builds it)."""
    umax = [0] * (half + 2)
    vmax = math.floor(half * math.sqrt(2.0) / 2 + 1)
    vmin = math.ceil(half * math.sqrt(2.0) / 2)
    for v in range(vmax + 1):
        umax[v] = round(math.sqrt(half * half - v * v))
    v0 = 0
    for v in range(half, vmin - 1, -1):
        while umax[v0] == umax[v0 + 1]:
            v0 += 1
        umax[v] = v0
        v0 += 1
    return np.array(umax[:half + 1], np.int64)


UMAX = _disc_rows(_HALF)


def kernel(fn):
    """``fn`` compiled by numba without the GIL, its machine code cached on disk when numba
    finds a writable place for it (else numba refuses caching: compiled anew per process)."""
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(nogil=True)(fn)


def level_scales(scale: float, levels: int) -> np.ndarray:
    """Each level's scale factor (float32) as ORB computes it: (float)scale multiplied in float32
    level by level (1.2^3 is 1.7280002, not the 1.728 of a float32 of the exact power: ORB
    reports a level-3 keypoint at x_3 times the former)."""
    out = np.ones(levels, np.float32)
    for level in range(1, levels):
        out[level] = out[level - 1] * np.float32(scale)
    return out


def level_sizes(width: int, height: int, scale: float, levels: int) -> list[tuple[int, int]]:
    """(width, height) of each pyramid level as ORB sizes them: cvRound(n / scale_l)."""
    return [(int(np.rint(np.float32(width) / s)), int(np.rint(np.float32(height) / s)))
            for s in level_scales(scale, levels)]


def pyramid(img: np.ndarray, scale: float, levels: int) -> list[np.ndarray]:
    """ORB's scale pyramid of an 8-bit image: level 0 is the image, each next level the one
    above resized (INTER_LINEAR_EXACT) to ``level_sizes``."""
    out = [img]
    for w, h in level_sizes(img.shape[1], img.shape[0], scale, levels)[1:]:
        if w < 1 or h < 1:
            break
        out.append(cv2.resize(out[-1], (w, h), interpolation=cv2.INTER_LINEAR_EXACT))
    return out


def corners(fast, level_img: np.ndarray) -> np.ndarray:
    """FAST corners (N x 2 int32, x y) of one pyramid level at least EDGE_PX from its edges
    (ORB's ``runByImageBorder``), in FAST's (row-major) order. FAST runs on the level less a
    margin of EDGE_PX - 4: it scores pixels 3 px in from its image's edge, so those one pixel
    outside the kept band are scored and suppress their neighbours as in the whole level."""
    h, w = level_img.shape
    if h <= 2 * EDGE_PX or w <= 2 * EDGE_PX:
        return np.zeros((0, 2), np.int32)
    m = EDGE_PX - 4
    kps = fast.detect(level_img[m:h - m, m:w - m], None)
    if not kps:
        return np.zeros((0, 2), np.int32)
    xy = np.rint(cv2.KeyPoint_convert(kps)).astype(np.int32) + m
    keep = ((xy[:, 0] >= EDGE_PX) & (xy[:, 0] < w - EDGE_PX)
            & (xy[:, 1] >= EDGE_PX) & (xy[:, 1] < h - EDGE_PX))
    return xy[keep]


@kernel
def _harris(img, xy, out):  # pragma: no cover - numba-compiled
    # on the flat image, indexed by unsigned ints, as _angles (a sixth faster than 2-D
    # indexing); the sums fit int32: 49 squared Sobel responses of at most 4 x 255
    r = HARRIS_BLOCK // 2
    w = img.shape[1]
    flat = img.reshape(-1)
    for i in range(xy.shape[0]):
        c0 = (np.int64(xy[i, 1]) - r) * w + np.int64(xy[i, 0]) - r
        a = np.int32(0)
        b = np.int32(0)
        c = np.int32(0)
        for dy in range(HARRIS_BLOCK):
            for dx in range(HARRIS_BLOCK):
                o = c0 + dy * w + dx
                nw = np.int32(flat[np.uint64(o - w - 1)])
                n = np.int32(flat[np.uint64(o - w)])
                ne = np.int32(flat[np.uint64(o - w + 1)])
                sw = np.int32(flat[np.uint64(o + w - 1)])
                so = np.int32(flat[np.uint64(o + w)])
                se = np.int32(flat[np.uint64(o + w + 1)])
                ix = ((np.int32(flat[np.uint64(o + 1)]) - np.int32(flat[np.uint64(o - 1)])) * 2
                      + (ne - nw) + (se - sw))
                iy = (so - n) * 2 + (sw - nw) + (se - ne)
                a += ix * ix
                b += iy * iy
                c += ix * iy
        fa, fb, fc = np.float32(a), np.float32(b), np.float32(c)
        s = fa + fb
        out[i] = (fa * fb - fc * fc - HARRIS_K * s * s) * HARRIS_SCALE


@kernel
def _fast_atan2(y, x):  # pragma: no cover - numba-compiled
    ax, ay = abs(x), abs(y)
    if ax >= ay:
        c = ay / (ax + _EPS)
        c2 = c * c
        a = (((_P7 * c2 + _P5) * c2 + _P3) * c2 + _P1) * c
    else:
        c = ax / (ay + _EPS)
        c2 = c * c
        a = _F90 - (((_P7 * c2 + _P5) * c2 + _P3) * c2 + _P1) * c
    if x < 0:
        a = _F180 - a
    if y < 0:
        a = _F360 - a
    return a


@kernel
def _angles(img, xy, umax, out):  # pragma: no cover - numba-compiled
    # on the flat image, indexed by unsigned ints (no negative-index wrap to check: 2.4x
    # faster than 2-D indexing)
    half = umax.shape[0] - 1
    w = img.shape[1]
    flat = img.reshape(-1)
    for i in range(xy.shape[0]):
        c = np.int64(xy[i, 1]) * w + np.int64(xy[i, 0])
        m01 = np.int32(0)
        m10 = np.int32(0)
        for u in range(-half, half + 1):
            m10 += np.int32(u) * np.int32(flat[np.uint64(c + u)])
        for v in range(1, half + 1):
            vsum = np.int32(0)
            d = umax[v]
            up, dn = c + v * w, c - v * w
            for u in range(-d, d + 1):
                plus = np.int32(flat[np.uint64(up + u)])
                minus = np.int32(flat[np.uint64(dn + u)])
                vsum += plus - minus
                m10 += np.int32(u) * (plus + minus)
            m01 += np.int32(v) * vsum
        out[i] = _fast_atan2(np.float32(m01), np.float32(m10))


def _inside(img: np.ndarray, xy: np.ndarray, margin: int) -> None:
    """Refuse positions whose ``margin`` neighbourhood leaves the image (the kernels do not
    check bounds)."""
    if xy.size and (xy.min() < margin or xy[:, 0].max() >= img.shape[1] - margin
                    or xy[:, 1].max() >= img.shape[0] - margin):
        raise ValueError(f"corners nearer than {margin} px to the image's edge")


def harris_responses(level_img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """ORB's Harris response (float32) of each corner ``xy`` (N x 2 int32) of an 8-bit level."""
    xy = np.ascontiguousarray(xy, np.int32)
    _inside(level_img, xy, HARRIS_BLOCK // 2 + 1)
    out = np.empty(xy.shape[0], np.float32)
    _harris(np.ascontiguousarray(level_img, np.uint8), xy, out)
    return out


def ic_angles(level_img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """ORB's orientation (degrees, [0, 360), float32) of each keypoint ``xy`` (N x 2 int32) of
    an 8-bit level: the direction of the intensity centroid over the radius-15 disc."""
    xy = np.ascontiguousarray(xy, np.int32)
    _inside(level_img, xy, _HALF)
    out = np.empty(xy.shape[0], np.float32)
    _angles(np.ascontiguousarray(level_img, np.uint8), xy, UMAX, out)
    return out


# ORB's descriptor: 256 intensity comparisons between point pairs of the 31 x 31 patch, on the
# level blurred by a 7 x 7 Gaussian of sigma 2, the pairs rotated by the keypoint's angle
BLUR_PX = 7
BLUR_SIGMA = 2.0
DESCRIPTOR_BYTES = 32
_RAD = np.float32(math.pi / 180.0)  # orb.cpp: angle *= (float)(CV_PI / 180.f)
_PROBE_STEP = 40  # px between probed keypoints: a patch (31) plus the blur's reach (2 x 3)
_BLUR_KERNEL = cv2.getGaussianKernel(BLUR_PX, BLUR_SIGMA)
_pairs: np.ndarray | None = None
_points: tuple[np.ndarray, np.ndarray, int] | None = None  # the pairs' x and y, their reach (px)


def blurred(level_img: np.ndarray) -> np.ndarray:
    """A pyramid level blurred as ORB blurs it before describing: the 7 x 7 Gaussian of sigma
    2, BORDER_REFLECT_101, summed in floating point and rounded (cv2.sepFilter2D of the kernel).
    cv2.GaussianBlur's 8-bit fixed-point filter rounds differently: 0.2 % of the descriptor
    bits on the sample log differ from ORB's (tests/vision/test_orb.py compares with cv2)."""
    return cv2.sepFilter2D(level_img, -1, _BLUR_KERNEL, _BLUR_KERNEL,
                           borderType=cv2.BORDER_REFLECT_101)


def _probe_bits(background: int, impulse: int) -> tuple[np.ndarray, np.ndarray]:
    """ORB's descriptors (P x 256 bits) of P angle-0 level-0 keypoints, each with one pixel of
    ``impulse`` on ``background`` at a different offset of its patch (P = 31 x 31 offsets), and
    the blurred images' values (P x 31 x 31, the patch of each keypoint) that ORB compared."""
    offs = np.arange(-_HALF, _HALF + 1)
    n = offs.size
    size = 2 * EDGE_PX + n * _PROBE_STEP
    img = np.full((size, size), background, np.uint8)
    centre = EDGE_PX + _PROBE_STEP // 2 + _PROBE_STEP * np.arange(n)
    cy, cx = np.meshgrid(centre, centre, indexing="ij")
    oy, ox = np.meshgrid(offs, offs, indexing="ij")
    img[(cy + oy).ravel(), (cx + ox).ravel()] = impulse
    kps = cv2.KeyPoint_convert(np.column_stack([cx.ravel(), cy.ravel()]).astype(np.float32),
                               float(PATCH_PX), 0.0, 0)
    out_kps, desc = cv2.ORB_create(edgeThreshold=EDGE_PX, patchSize=PATCH_PX).compute(img, kps)
    if desc is None or len(out_kps) != len(kps):
        raise RuntimeError("cv2.ORB dropped probe keypoints: its rBRIEF pattern cannot be derived")
    bits = np.unpackbits(desc, axis=1, bitorder="little").astype(bool)
    blur = blurred(img)
    win = offs[None, :]
    patch = blur[(cy.ravel()[:, None] + win)[:, :, None], (cx.ravel()[:, None] + win)[:, None, :]]
    return bits, patch.reshape(n * n, n * n)


def rbrief_pairs() -> np.ndarray:
    """ORB's 256 rBRIEF point pairs (256 x 4 float32: x1 y1 x2 y2, px from the keypoint; bit i
    of a descriptor is 1 when the blurred level at the rotated (x1, y1) is darker than at
    (x2, y2)), derived once a process from the installed cv2 by probing (about 40 ms CPU), not
    written out: the learned table is OpenCV's, kept out of this code base, and probing makes
    the kernel follow the cv2 it is checked against. Each probe is an angle-0 keypoint with one
    bright (then one dark) pixel at an offset of its patch; ``blurred`` gives the values ORB
    compared, so each bit's pair is the one whose predicted comparisons over all
    probes are the bits cv2 gave; a bit without exactly one such pair is an error."""
    global _pairs
    if _pairs is not None:
        return _pairs
    n = PATCH_PX * PATCH_PX
    offs = np.arange(-_HALF, _HALF + 1)
    pos = np.column_stack([np.tile(offs, PATCH_PX), np.repeat(offs, PATCH_PX)])  # row-major
    bright_bits, bright = _probe_bits(0, 255)
    dark_bits, dark = _probe_bits(255, 0)
    # values[c, p]: the blurred value at patch position p with the impulse at offset c
    values = np.concatenate([bright, dark])
    bits = np.concatenate([bright_bits, dark_bits])
    background = np.repeat(np.array([0, 255], np.uint8), n)[:, None]
    moved = values != background  # probe c moved position p
    out = np.empty((256, 4), np.float32)
    for i in range(256):
        # bit 1 under a bright impulse: it moved (x2, y2) up; under a dark one: it moved
        # (x1, y1) down. Each point is among the positions every such probe moved
        ones = bits[:, i]
        c1 = np.flatnonzero(moved[n:][ones[n:]].all(axis=0))
        c2 = np.flatnonzero(moved[:n][ones[:n]].all(axis=0))
        pred = values[:, c1][:, :, None] < values[:, c2][:, None, :]  # probes x p1 x p2
        hit = np.argwhere((pred == ones[:, None, None]).all(axis=0))
        if len(hit) != 1:
            raise RuntimeError(f"cv2.ORB's rBRIEF bit {i}: {len(hit)} point pairs fit the "
                               "probes, not one")
        out[i, :2], out[i, 2:] = pos[c1[hit[0, 0]]], pos[c2[hit[0, 1]]]
    _pairs = out
    return out


_ROUND = np.float32(1.5 * 2**23)  # x + this - this: x rounded to nearest, ties to even


@kernel
def _describe(img, xy, angle, px, py, out):  # pragma: no cover - numba-compiled
    # px, py: the pairs' points in order (x1 y1 of pair 0, then x2 y2, then pair 1 ...)
    w = img.shape[1]
    flat = img.reshape(-1)
    n = px.shape[0]
    at = np.empty(n, np.int64)  # each rotated point's offset in the flat image
    for i in range(xy.shape[0]):
        c = np.int64(xy[i, 1]) * w + np.int64(xy[i, 0])
        t = angle[i] * _RAD
        a = np.float32(math.cos(np.float64(t)))
        b = np.float32(math.sin(np.float64(t)))
        for j in range(n):  # a loop LLVM vectorizes
            # as orb.cpp: float products, cvRound (to nearest, ties to even: exact by the
            # float32 magic number for |x| < 2^22)
            x = (px[j] * a - py[j] * b) + _ROUND - _ROUND
            y = (px[j] * b + py[j] * a) + _ROUND - _ROUND
            at[j] = c + np.int64(y) * w + np.int64(x)
        for byte in range(DESCRIPTOR_BYTES):
            val = 0
            for k in range(8):
                j = 2 * (byte * 8 + k)
                if flat[np.uint64(at[j])] < flat[np.uint64(at[j + 1])]:
                    val |= 1 << k
            out[i, byte] = val


def descriptors(blurred_level: np.ndarray, xy: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """ORB's rBRIEF descriptors (N x 32 uint8) of keypoints ``xy`` (N x 2 int32, the level's
    pixels) at ``angle`` (degrees, float32) on a level ``blurred`` as ORB blurs it."""
    global _points
    if _points is None:
        pairs = rbrief_pairs()
        # the farthest a rotated point lies from the keypoint, plus cvRound's half pixel
        reach = int(np.ceil(np.hypot(pairs[:, 0::2], pairs[:, 1::2]).max() + 0.5))
        _points = pairs[:, 0::2].ravel(), pairs[:, 1::2].ravel(), reach
    px, py, reach = _points
    xy = np.ascontiguousarray(xy, np.int32)
    _inside(blurred_level, xy, reach)
    out = np.empty((xy.shape[0], DESCRIPTOR_BYTES), np.uint8)
    _describe(np.ascontiguousarray(blurred_level, np.uint8), xy,
              np.ascontiguousarray(angle, np.float32), px, py, out)
    return out
