"""vtr's ORB front end (OpenCV's FAST per pyramid level, the grid, ORB's orientation, OpenCV's
ORB descriptors) against OpenCV's ORB itself on real images: the same candidates, scores,
angles and descriptors; descriptors that match across rotation and scale; and no crash or
hang on crafted images."""

import cv2
import numpy as np
import pytest

from tests.helpers.paths import SAMPLE, shared
from vtr_cli.logs.reader import open_log
from vtr_cli.logs.stereo import StereoStream, detect_stereo, resolve_calibration
from vtr_cli.model.camera import StereoCalibration
from vtr_cli.vision.features import (
    EDGE_PX,
    ORB_FAST_THRESHOLD,
    ORB_LEVELS,
    ORB_SCALE,
    StereoFeatures,
)

# OpenCV's ORB takes the angle with fastAtan2, a 7th-order polynomial about 0.01 deg from the
# true angle; vtr takes the true atan2 of the same moments
ANGLE_TOL_DEG = 0.01


def attribute(kps, name: str, dtype=np.float32) -> np.ndarray:
    """One attribute of each cv2.KeyPoint (``response``, ``angle``, ``size``) as an array."""
    return np.array([getattr(k, name) for k in kps], dtype)


def sample_image() -> np.ndarray:
    """The third left image of the sample teach log (640 x 480, the simulator's texture)."""
    log = open_log(SAMPLE / "exp1-teach.mcap")
    topics = detect_stereo(log)
    frames = iter(StereoStream(log, topics, resolve_calibration(log, topics)))
    for _ in range(3):
        frame = next(frames)
    return frame.left


def kitti_image() -> np.ndarray:
    """A left image of the KITTI straight sequence (1226 x 370), or skip."""
    path = shared("kitti-straight") / "image_l" / "000040.png"
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


@pytest.fixture(scope="module", params=["sample", "kitti"])
def image(request) -> np.ndarray:
    return sample_image() if request.param == "sample" else kitti_image()


def uncapped() -> cv2.ORB:
    """OpenCV's ORB with vtr's settings, FAST's score and caps that do not bind (a million
    keypoints): every FAST corner of every level, oriented."""
    return cv2.ORB_create(nfeatures=10**6, scaleFactor=ORB_SCALE, nlevels=ORB_LEVELS,
                          fastThreshold=ORB_FAST_THRESHOLD, scoreType=cv2.ORB_FAST_SCORE)


def calibration(img: np.ndarray) -> StereoCalibration:
    h, w = img.shape
    return StereoCalibration(w, h, 500.0, 500.0, w / 2, h / 2, 0.12, "test")


def by_place(kps) -> dict[tuple[float, float, int], int]:
    """Index of each keypoint by (reported x, y, level)."""
    pt = cv2.KeyPoint_convert(kps)
    return {(float(x), float(y), k.octave): i
            for i, ((x, y), k) in enumerate(zip(pt, kps, strict=True))}


def test_the_candidates_are_orbs_keypoints_with_its_scores_and_angles(image):
    """Uncapped, ORB keeps every FAST corner of every level away from the 31 px edge: vtr's
    candidates are that set, at ORB's reported positions (x_l times the float32 level scale),
    with ORB's FAST scores, and oriented as ORB orients them."""
    ref = uncapped().detect(image, None)
    f = StereoFeatures(calibration(image), parallel=False)
    pyr, xy, level, response = f._corners(image, 0)
    pt = f._reported(xy, level)
    mine = {(float(x), float(y), int(lv)): i
            for i, ((x, y), lv) in enumerate(zip(pt, level, strict=True))}
    theirs = by_place(ref)
    assert len(ref) > 5000  # textured images: thousands of corners
    assert mine.keys() == theirs.keys()
    keys = list(theirs)
    i, j = [mine[k] for k in keys], [theirs[k] for k in keys]
    assert np.array_equal(response[i], attribute(ref, "response")[j])
    assert set(np.unique(level)) == set(range(ORB_LEVELS))
    angle = f._oriented(pyr, xy, level)
    diff = (angle[i] - attribute(ref, "angle")[j] + 180) % 360 - 180
    assert np.max(np.abs(diff)) <= ANGLE_TOL_DEG


def test_the_chosen_keypoints_are_the_grids_choice_of_orbs_with_orbs_descriptors(image):
    """``detect`` gives what the grid chooses of ORB's uncapped keypoints, each with ORB's
    size and score, and the descriptor ``cv2.ORB.compute`` gives it (bit for bit)."""
    ref = uncapped().detect(image, None)
    f = StereoFeatures(calibration(image), parallel=False)
    kps, desc = f.detect(image)
    expected = f._spread(cv2.KeyPoint_convert(ref), attribute(ref, "response"), image.shape)
    theirs = by_place(ref)
    got = [theirs[k] for k in by_place(kps)]
    assert sorted(got) == sorted(expected.tolist())
    assert len(kps) == f.n_features and desc.shape == (f.n_features, 32)
    for name in ("size", "response"):
        assert np.array_equal(attribute(kps, name), attribute([ref[g] for g in got], name))
    kept, ref_desc = uncapped().compute(image, kps)
    assert len(kept) == len(kps)
    assert np.array_equal(desc, ref_desc)


def warped(img: np.ndarray, deg: float, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The image turned by ``deg`` and zoomed by ``scale`` about its centre, and the 2 x 3
    map of a point of the image to the warped one."""
    h, w = img.shape
    M = cv2.getRotationMatrix2D((w / 2, h / 2), deg, scale)
    return cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_LINEAR), M


def correct_matches(a, da, b, db, M) -> tuple[int, list]:
    """Cross-checked Hamming matches of (keypoints, descriptors) ``a`` to ``b`` whose
    keypoint in ``b`` lies within 3 px of where ``M`` takes its keypoint in ``a``: how many,
    and their levels in ``b``."""
    m = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(da, db)
    pa = cv2.KeyPoint_convert([a[x.queryIdx] for x in m])
    pb = cv2.KeyPoint_convert([b[x.trainIdx] for x in m])
    ok = np.linalg.norm(pa @ M[:, :2].T + M[:, 2] - pb, axis=1) < 3.0
    return int(ok.sum()), [b[x.trainIdx].octave for x, good in zip(m, ok, strict=True) if good]


@pytest.mark.parametrize("deg, scale", [(25.0, 1.0), (90.0, 1.0), (25.0, 1.3)])
def test_descriptors_match_across_rotation_and_scale(image, deg, scale):
    """The image and itself turned (and zoomed): most cross-checked descriptor matches are
    correct (more than half: a robust estimator's need; descriptors without the keypoints'
    angles get a few percent right at 25 deg). Zoomed by 1.3, a corner of level l appears at
    level l + 1.4 (1.2 apart): most correct matches lie above level 0, by the pyramid."""
    f = StereoFeatures(calibration(image), parallel=False)
    other, M = warped(image, deg, scale)
    a, da = f.detect(image)
    b, db = f.detect(other)
    correct, levels = correct_matches(a, da, b, db, M)
    matches = len(cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(da, db))
    assert correct > 0.5 * matches
    if scale > 1:
        assert np.mean(np.asarray(levels) > 0) > 0.5


@pytest.mark.parametrize("shape, fill", [((480, 640), 0), ((480, 640), 255), ((1, 1), 7),
                                          ((30, 30), None), ((62, 200), None),
                                          ((63, 63), None), ((90, 90), None),
                                          ((370, 1226), None)])
def test_crafted_images_give_orbs_keypoints_without_failing(shape, fill):
    """Flat images have no corners, images within ORB's 31 px border none at all, small ones
    a few at level 0 only: as many as ORB's (uncapped) up to n_features, and no stereo
    points where there are none."""
    rng = np.random.default_rng(1)
    img = (np.full(shape, fill, np.uint8) if fill is not None
           else rng.integers(0, 256, shape, dtype=np.uint8))
    f = StereoFeatures(calibration(img), parallel=False)
    kps, desc = f.detect(img)
    assert len(kps) == min(len(uncapped().detect(img, None)), f.n_features)
    if fill is not None or min(shape) <= 2 * EDGE_PX:
        assert kps == [] and desc is None
        assert len(f(img, img)) == 0
    elif min(shape) > 80:
        assert len(kps) > 0 and desc.shape == (len(kps), 32)


def test_a_strided_image_is_detected_as_its_contiguous_copy():
    """Every other column of a wider image (a view), as its copy would be; 16 bits refused
    (the log readers give 8-bit gray images: logs/images.py shifts 16-bit ones down)."""
    img = np.random.default_rng(2).integers(0, 256, (480, 1280), dtype=np.uint8)
    view = img[:, ::2]
    f = StereoFeatures(calibration(view), parallel=False)
    kps, desc = f.detect(view)
    kc, dc = f.detect(np.ascontiguousarray(view))
    assert len(kps) > 0 and np.array_equal(desc, dc)
    assert np.array_equal(cv2.KeyPoint_convert(kps), cv2.KeyPoint_convert(kc))
    with pytest.raises(ValueError, match="8-bit"):
        f.detect(img.astype(np.uint16))
