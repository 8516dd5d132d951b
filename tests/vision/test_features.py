"""Stereo features: disparity refinement, row matching, uniqueness, triangulation, on synthetic
pairs whose disparity is known exactly."""

import cv2
import numpy as np
import pytest

from vtr_cli.model.camera import StereoCalibration
from vtr_cli.vision.features import (
    MAX_ROW_ERROR_PX,
    ORB_FAST_THRESHOLD,
    ORB_LEVELS,
    ORB_SCALE,
    StereoFeatures,
    hamming,
    match_rows,
    refine_disparity,
    unique_matches,
)

W, H = 640, 480


def texture(seed: int = 0) -> np.ndarray:
    """A textured 8-bit image: smoothed noise (blobs of a few pixels, corners everywhere)."""
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (H, W)).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def shifted(img: np.ndarray, dx: float) -> np.ndarray:
    """The image moved left by ``dx`` px (a fronto-parallel plane at disparity ``dx``)."""
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    return cv2.remap(img, xs + dx, ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def test_disparity_refinement_finds_the_sub_pixel_shift_and_refuses_the_range_end():
    left = texture()
    right = shifted(left, 7.3)
    pl = np.array([[x, y] for x in range(60, 580, 40) for y in range(60, 420, 40)], np.float32)
    pr = pl - [7.0, 0.0]  # a whole-pixel match: the refinement finds the remaining -0.3 px
    corr, found = refine_disparity(left, right, pl, pr.astype(np.float32))
    assert found.all()
    # a parabola through SSD samples of a smooth texture is biased by well under 0.1 px
    assert np.max(np.abs((pl[:, 0] - pr[:, 0] - corr) - 7.3)) < 0.1
    # a match 4 px off lies outside the +-2 px search: its minimum sits at the range end and
    # the point is refused (issue 12, defect 5: it was kept, unrefined)
    _, found = refine_disparity(left, right, pl, (pl - [3.0, 0.0]).astype(np.float32))
    assert not found.any()


def test_disparity_refinement_refuses_images_that_are_not_8_bit():
    """Its sums are exact integer sums of 8-bit samples: a float image would be truncated."""
    left = texture()
    pl = np.array([[100.0, 100.0]], np.float32)
    with pytest.raises(ValueError, match="8-bit"):
        refine_disparity(left.astype(np.float32), left, pl, pl - [3.0, 0.0])


def test_disparity_refinement_refuses_point_lists_of_two_lengths():
    """Review 6: each left point refines one right point: a right list shorter than the
    left, or points that are not N x 2, are refused, not broadcast. No points is no work:
    nothing to refine (remap refuses empty maps)."""
    left = texture()
    pl = np.array([[100.0, 100.0], [200.0, 150.0], [300.0, 200.0]], np.float32)
    for a, b in ((pl, pl[:2] - [3.0, 0.0]), (pl[:, :1], pl - [3.0, 0.0]),
                 (pl, (pl - [3.0, 0.0])[:, :1])):
        with pytest.raises(ValueError, match="N x 2"):
            refine_disparity(left, left, np.ascontiguousarray(a, np.float32),
                             np.ascontiguousarray(b, np.float32))
    corr, found = refine_disparity(left, left, pl[:0], pl[:0])
    assert corr.shape == found.shape == (0,)
    assert corr.dtype == np.float32 and found.dtype == bool


def test_hamming_counts_every_differing_bit():
    """Bit distances against a bit-by-bit count, from 0 to all 256 bits (the four 64-bit
    words' counts are summed within one 32-bit word: 256 must not wrap to 0)."""
    rng = np.random.default_rng(7)
    a = rng.integers(0, 256, (500, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (500, 32), dtype=np.uint8)
    b[0], b[1], b[2] = a[0], ~a[1], a[2]  # 0, 256 and (below) 1 bit apart
    b[2, 5] ^= 16
    expected = np.unpackbits(a ^ b, axis=1).sum(axis=1)
    got = hamming(a, b)
    assert got.dtype == np.int32 and got.tolist() == expected.tolist()
    assert got[:3].tolist() == [0, 256, 1]
    assert hamming(a[:0], b[:0]).shape == (0,)


def test_unique_matches_take_each_querys_best_and_give_each_target_one_query():
    q = np.array([0, 0, 1, 1, 2])
    t = np.array([5, 6, 5, 7, 8])
    d = np.array([10, 30, 12, 40, 60])
    qi, ti = unique_matches(q, t, d, max_dist=50, ratio=0.9)
    # 0 and 1 both want 5: 0 is closer; 2's only candidate is beyond max_dist
    assert qi.tolist() == [0] and ti.tolist() == [5]
    # a second-best as close as the best (ratio) refuses the query
    qi, _ = unique_matches(np.array([0, 0]), np.array([1, 2]), np.array([20, 21]), 50, 0.9)
    assert qi.size == 0


def test_row_matching_uses_the_row_threshold_scaled_by_the_pyramid_level():
    rng = np.random.default_rng(1)
    desc = rng.integers(0, 256, (4, 32), dtype=np.uint8)
    ptl = np.array([[300, 100], [300, 200], [300, 300], [300, 400]], np.float32)
    dy = [0.9 * MAX_ROW_ERROR_PX, 1.1 * MAX_ROW_ERROR_PX,
          1.1 * MAX_ROW_ERROR_PX, 0.9 * MAX_ROW_ERROR_PX * ORB_SCALE ** 2]
    ptr = ptl - np.array([[20, -d] for d in dy], np.float32)
    lvl = np.array([0, 0, 1, 2], np.uint8)
    qi, ti = match_rows(ptl, desc, lvl, ptr, desc.copy(), lvl)
    # level 0 within the threshold, level 1 within 1.2x it, level 2 within 1.44x it; the
    # second (level 0, 1.1x) is off its row
    assert sorted(qi.tolist()) == [0, 2, 3] and np.array_equal(qi, ti)


def test_row_matching_pairs_corners_of_one_pyramid_level_only():
    """A rectified pair sees a point at one depth from both cameras, so at one scale: a left
    corner whose same-level counterpart the right grid did not keep has no match, even where a
    look-alike of the next level lies on its row (the wrong 70 px disparity of a sky corner on
    the small scenario's first frame, whose counterpart was 10 px away)."""
    rng = np.random.default_rng(3)
    desc = rng.integers(0, 256, (2, 32), dtype=np.uint8)
    ptl = np.array([[300, 100], [300, 200]], np.float32)
    ptr = ptl - [30, 0]
    qi, ti = match_rows(ptl, desc, np.array([1, 1], np.uint8), ptr, desc.copy(),
                        np.array([0, 1], np.uint8))
    assert qi.tolist() == [1] and ti.tolist() == [1]
    # nor does a same-level rival count against a match (the ratio test) from another level
    ptr = np.vstack([ptl - [30, 0], ptl[:1] - [50, 0]]).astype(np.float32)
    dr = np.vstack([desc, desc[:1]])
    qi, ti = match_rows(ptl[:1], desc[:1], np.array([0], np.uint8), ptr[[0, 2]], dr[[0, 2]],
                        np.array([0, 1], np.uint8))
    assert qi.tolist() == [0] and ti.tolist() == [0]


def test_row_matching_refuses_a_right_point_right_of_the_left_one():
    desc = np.random.default_rng(2).integers(0, 256, (1, 32), dtype=np.uint8)
    ptl = np.array([[300, 100]], np.float32)
    qi, _ = match_rows(ptl, desc, np.zeros(1, np.uint8), ptl + [5, 0], desc,
                       np.zeros(1, np.uint8))
    assert qi.size == 0  # negative disparity: behind the cameras


@pytest.fixture
def cal():
    return StereoCalibration(W, H, 500.0, 500.0, 320.0, 240.0, 0.12, "test")


def test_a_plane_at_known_disparity_triangulates_to_its_depth(cal):
    left = texture(3)
    pts = StereoFeatures(cal, parallel=False)(left, shifted(left, 12.4))
    assert len(pts) > 300  # a textured plane: most corners match
    depth = 500.0 * 0.12 / 12.4
    # the 0.1 px refinement bound at 12.4 px disparity: 0.8 % of the depth
    assert np.median(np.abs(pts.xyz[:, 2] / depth - 1)) < 0.1 / 12.4
    assert pts.level.shape == (len(pts),) and pts.level.max() < 4
    assert np.all(pts.size > 0) and np.all(pts.response >= 0)


def per_cell(f: StereoFeatures, kps) -> np.ndarray:
    """How many of the keypoints ``kps`` (of a W x H image) lie in each of ``f``'s grid cells."""
    pt = cv2.KeyPoint_convert(kps)
    cx = np.minimum((pt[:, 0] * f.cells_x / W).astype(int), f.cells_x - 1)
    cy = np.minimum((pt[:, 1] * f.cells_y / H).astype(int), f.cells_y - 1)
    return np.bincount(cy * f.cells_x + cx, minlength=f.cells_x * f.cells_y)


def test_features_spread_over_the_image(cal):
    """A pair whose right half has fainter texture: every cell of the bucketing grid keeps its
    share of the features (or all the corners it has), where plain ORB lets the strong half's
    corners take nearly all of them."""
    left = texture(4).astype(np.float32)
    left[:, W // 2:] = 128 + 0.8 * (left[:, W // 2:] - 128)
    left = left.astype(np.uint8)
    f = StereoFeatures(cal, n_features=600, parallel=False)

    every = cv2.ORB_create(nfeatures=10**6, scaleFactor=ORB_SCALE, nlevels=ORB_LEVELS,
                           fastThreshold=ORB_FAST_THRESHOLD)
    candidates = per_cell(f, every.detect(left, None))
    kps, desc = f.detect(left)
    assert len(kps) == 600 and desc.shape == (600, 32)
    share = 600 // (f.cells_x * f.cells_y)
    assert np.all(per_cell(f, kps) >= np.minimum(candidates, share))
    plain = cv2.ORB_create(nfeatures=600, scaleFactor=1.2, nlevels=4, fastThreshold=20)
    x_plain = cv2.KeyPoint_convert(plain.detect(left, None))[:, 0]
    x = cv2.KeyPoint_convert(kps)[:, 0]
    assert np.mean(x >= W // 2) > np.mean(x_plain >= W // 2)


def test_a_bright_half_does_not_take_orbs_budget_from_the_faint_halfs_cells(cal):
    """Issue 15: sunlit walls (several times the ground's corner response) above faint ground.
    Every cell keeps its share of all the image's corners (or all it has), counted by an ORB
    without a cap: ORB's own budget, spent on the strongest corners before the grid chooses,
    must not leave the faint half's cells with none (every corner is a candidate; at an ORB
    budget of 2 x 1,200 the faint half kept none)."""
    img = texture(5).astype(np.float32)
    img[H // 2:] = 128 + 0.5 * (img[H // 2:] - 128)  # corner response ~6x lower below
    img = img.astype(np.uint8)
    f = StereoFeatures(cal, parallel=False)

    every = cv2.ORB_create(nfeatures=10**6, scaleFactor=ORB_SCALE, nlevels=ORB_LEVELS,
                           fastThreshold=ORB_FAST_THRESHOLD).detect(img, None)
    kps, _ = f.detect(img)
    share = f.n_features // (f.cells_x * f.cells_y)
    faint = per_cell(f, kps).reshape(f.cells_y, f.cells_x)[f.cells_y // 2:]
    assert np.all(faint > 0)
    assert np.all(per_cell(f, kps) >= np.minimum(per_cell(f, every), share))


def test_keypoints_are_placed_on_the_full_images_pixel_grid_at_every_level(cal):
    """ORB reports a level-l keypoint at x_l * 1.2^l, but its pyramid's pixel centres lie at
    (x_l + 0.5) W / W_l - 0.5 (``cv2.resize``): 0.1-0.46 px off on a 640 x 480 image. A
    position that does not depend on where the pixel grid starts is the same whether the
    pair is seen as it is or turned by 180 deg (right and left swapped, so that the disparity
    stays positive): rows must then agree exactly, at every level."""
    left = texture(3)
    right = shifted(left, 12.0)
    f = StereoFeatures(cal, parallel=False)
    a = f(left, right)
    b = f(np.ascontiguousarray(right[::-1, ::-1]), np.ascontiguousarray(left[::-1, ::-1]))
    # b's left image is the turned right one: its point at (u, v) is the right image's
    # (W - 1 - u, H - 1 - v), which lies at + disparity in the left image
    back = np.column_stack([W - 1 - b.uv[:, 0] + 500.0 * 0.12 / b.xyz[:, 2], H - 1 - b.uv[:, 1]])
    for level in range(4):
        pa, pb = a.uv[a.level == level], back[b.level == level]
        d2 = ((pa[:, None] - pb[None]) ** 2).sum(-1)
        j = d2.argmin(axis=1)
        same = d2[np.arange(len(pa)), j] < 1.5 ** 2  # the same corner, found in both
        assert same.sum() > 30
        # the float32 rounding of positions; the old placement was 0.1-0.46 px off in rows
        assert abs(np.median(pb[j[same], 1] - pa[same, 1])) < 0.01


def test_disparity_is_unbiased_at_every_pyramid_level(cal):
    """A plane at a known sub-pixel disparity: each level's median disparity within 0.05 px
    (the agreement issue 12 asks of an independent estimate; a 0.05 px bias at 12.4 px is a
    0.4 % depth scale)."""
    left = texture(5)
    pts = StereoFeatures(cal, parallel=False)(left, shifted(left, 12.4))
    d = 500.0 * 0.12 / pts.xyz[:, 2]
    for level in range(4):
        assert (pts.level == level).sum() > 30
        assert abs(np.median(d[pts.level == level]) - 12.4) < 0.05


@pytest.mark.parametrize("huge_grid", [False, True])
def test_the_grid_keeps_each_cells_strongest_then_the_strongest_of_the_rest(cal, huge_grid):
    """The grid's choice against its definition, written out cell by cell: each cell's
    ``share`` strongest corners (equal responses in detection order), then the strongest of
    the others up to n_features, returned in detection order. Responses drawn from a few
    values (many ties, zero, -0.0 and negative ones) so that the order of ties decides; the
    huge grid takes the path for grids too large for one sort key."""
    rng = np.random.default_rng(3)
    n = 3000
    pts = rng.uniform([0, 0], [W, H], (n, 2))
    resp = rng.choice(np.array([-1e-4, -0.0, 0.0, 1e-5, 2e-5, 3e-5], np.float32), n)
    kps = [cv2.KeyPoint(float(x), float(y), 31.0, -1, float(r))
           for (x, y), r in zip(pts, resp, strict=True)]
    f = StereoFeatures(cal, n_features=500, parallel=False)
    if huge_grid:
        f.cells_x = 1 << 20  # cells of 640 / 2^20 px: each keypoint alone in its cell
    share = f.n_features // (f.cells_x * f.cells_y)
    cells: dict[int, list[int]] = {}
    for i, (x, y) in enumerate(pts):
        c = (min(int(np.float32(y) * f.cells_y / H), f.cells_y - 1) * f.cells_x
             + min(int(np.float32(x) * f.cells_x / W), f.cells_x - 1))
        cells.setdefault(c, []).append(i)
    first = set()
    for members in cells.values():
        first |= set(sorted(members, key=lambda i: -resp[i])[:share])  # sorted() is stable
    rest = sorted((i for i in range(n) if i not in first), key=lambda i: -resp[i])
    expected = sorted(first | set(rest[:f.n_features - len(first)]))
    chosen = f._spread(cv2.KeyPoint_convert(kps), resp, (H, W))
    assert chosen.tolist() == expected
