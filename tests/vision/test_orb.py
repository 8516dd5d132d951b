"""vtr's ORB stages (vision/orb.py, StereoFeatures.detect) against OpenCV's ORB itself, on real
images: the same candidates, Harris responses, angles and descriptors, and no crash or hang on
crafted images."""

import os
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from tests.helpers.paths import SAMPLE, shared
from vtr_cli.logs.reader import open_log
from vtr_cli.logs.stereo import StereoStream, detect_stereo, resolve_calibration
from vtr_cli.model.camera import StereoCalibration
from vtr_cli.vision import orb as orbk
from vtr_cli.vision.features import (
    ORB_FAST_THRESHOLD,
    ORB_LEVELS,
    ORB_SCALE,
    StereoFeatures,
)

# fastAtan2 is a polynomial about 0.01 deg from the true angle; vtr evaluates the same
# polynomial in float32, so only the order of float32 operations (or a fused multiply-add in
# either build) can differ: a few ulps of 360 deg (3e-5 deg each). A true atan2 would be up to
# 0.01 deg off and fail
ANGLE_TOL_DEG = 1e-4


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
    """OpenCV's ORB with vtr's settings and caps that do not bind (a million keypoints)."""
    return cv2.ORB_create(nfeatures=10**6, scaleFactor=ORB_SCALE, nlevels=ORB_LEVELS,
                          fastThreshold=ORB_FAST_THRESHOLD)


def calibration(img: np.ndarray) -> StereoCalibration:
    h, w = img.shape
    return StereoCalibration(w, h, 500.0, 500.0, w / 2, h / 2, 0.12, "test")


def by_place(kps) -> dict[tuple[float, float, int], int]:
    """Index of each keypoint by (reported x, y, level)."""
    pt = cv2.KeyPoint_convert(kps)
    return {(float(x), float(y), k.octave): i
            for i, ((x, y), k) in enumerate(zip(pt, kps, strict=True))}


def test_the_candidates_are_orbs_keypoints_with_its_responses_and_angles(image):
    """Uncapped, ORB keeps every FAST corner of every level away from the 31 px edge: vtr's
    candidates are that set, at ORB's reported positions (x_l times the float32 level scale),
    with ORB's Harris responses (the same float32 formula: equal to the bit) and angles."""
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
    angle = np.concatenate([orbk.ic_angles(p, xy[level == lv]) for lv, p in enumerate(pyr)])
    diff = (angle[i] - attribute(ref, "angle")[j] + 180) % 360 - 180
    assert np.max(np.abs(diff)) <= ANGLE_TOL_DEG


def test_the_chosen_keypoints_are_the_grids_choice_of_orbs_with_orbs_descriptors(image):
    """``detect`` gives what the grid chooses of ORB's uncapped keypoints, each with ORB's
    angle, size and descriptor (bit for bit: the same pattern on the same blurred pyramid)."""
    ref, ref_desc = uncapped().detectAndCompute(image, None)
    f = StereoFeatures(calibration(image), parallel=False)
    kps, desc = f.detect(image)
    expected = f._spread(cv2.KeyPoint_convert(ref), attribute(ref, "response"), image.shape)
    theirs = by_place(ref)
    got = [theirs[k] for k in by_place(kps)]
    assert sorted(got) == sorted(expected.tolist())
    assert len(kps) == f.n_features and desc.shape == (f.n_features, 32)
    assert np.array_equal(desc, ref_desc[got])
    for name in ("angle", "size", "response"):
        a, b = attribute(kps, name), attribute([ref[g] for g in got], name)
        assert np.max(np.abs(a - b)) <= (ANGLE_TOL_DEG if name == "angle" else 0.0)


def sensitive_angles() -> np.ndarray:
    """Angles (degrees, float32) among 200,000 random ones at which a rotated point of the
    pattern rounds differently when the angle's radians or its cosine and sine are taken in
    double rather than in ORB's float (or the cosine and sine in float): ORB's own roundings
    are only pinned down at such angles."""
    pairs = orbk.rbrief_pairs()
    px, py = pairs[:, 0::2].ravel(), pairs[:, 1::2].ravel()
    deg = np.random.default_rng(0).uniform(0, 360, 200_000).astype(np.float32)
    rad = deg * np.float32(np.pi / 180)

    def rounded(a, b):
        a, b = a.astype(np.float32)[:, None], b.astype(np.float32)[:, None]
        return np.concatenate([np.rint(px * a - py * b), np.rint(px * b + py * a)], axis=1)

    orbs = rounded(np.cos(rad.astype(np.float64)), np.sin(rad.astype(np.float64)))
    other = np.zeros(deg.size, bool)
    for a, b in ((np.cos(rad), np.sin(rad)),
                 (np.cos(np.radians(deg.astype(np.float64))),
                  np.sin(np.radians(deg.astype(np.float64))))):
        other |= (rounded(a, b) != orbs).any(axis=1)
    return deg[other]


# the real keypoints' angles, then all keypoints at angles where the rotated points' rounding
# is most sensitive (whole quadrants, 45 deg, near 360, the float-or-double ones above) and
# each at a random angle
@pytest.mark.parametrize("forced", [None, 0.0, 90.0, 180.0, 270.0, 45.0, 45.5, 359.9, 1e-3,
                                    "sensitive", "random"])
def test_the_descriptor_kernel_is_orbs_compute_at_every_level_and_angle(image, forced):
    """vtr's rBRIEF kernel on its own pyramid gives what cv2.ORB's ``compute`` gives for the
    same keypoints (every candidate, every level), bit for bit, at any angle."""
    f = StereoFeatures(calibration(image), parallel=False)
    pyr, xy, level, response = f._corners(image, 0)
    angle = f._oriented(pyr, xy, level)
    pt = f._reported(xy, level)
    kps = [cv2.KeyPoint(float(x), float(y), float(np.float32(31) * f.scales[lv]), float(a),
                        float(r), int(lv))
           for (x, y), lv, a, r in zip(pt, level, angle, response, strict=True)]
    if forced is not None:
        if forced == "sensitive":
            some = sensitive_angles()
            assert some.size > 10  # float and double differ at 1 in 5,000 random angles
            angle = np.resize(some, angle.size)
        elif forced == "random":
            angle = np.random.default_rng(2).uniform(0, 360, angle.size).astype(np.float32)
        else:
            angle = np.full(angle.size, forced, np.float32)
        for k, a in zip(kps, angle.tolist(), strict=True):
            k.angle = a
    kept, ref = uncapped().compute(image, kps)
    assert len(kept) == len(kps)  # ORB's compute dropped none of them
    desc = f._described(pyr, xy, level, angle)
    assert set(np.unique(level)) == set(range(ORB_LEVELS))
    assert np.array_equal(desc, ref)


def stereo_pairs(which: str, count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The first ``count`` stereo pairs of the sample teach log or of KITTI straight (or skip)."""
    if which == "sample":
        log = open_log(SAMPLE / "exp1-teach.mcap")
        topics = detect_stereo(log)
        frames = iter(StereoStream(log, topics, resolve_calibration(log, topics)))
        return [(f.left, f.right) for f, _ in zip(frames, range(count), strict=False)]
    root = shared("kitti-straight")
    return [tuple(cv2.imread(str(root / side / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
                  for side in ("image_l", "image_r")) for i in range(count)]


@pytest.mark.parametrize("which", ["sample", "kitti"])
def test_the_stereo_points_are_those_of_orbs_own_descriptors_pair_after_pair(which):
    """Every field of every stereo point, pair after pair, is what the same pipeline gives
    with cv2.ORB's ``compute`` describing the chosen keypoints (the describer vtr used before
    its own kernel): the kernel changes no point a map or a repeat is made of."""
    pairs = stereo_pairs(which, 6)
    mine = StereoFeatures(calibration(pairs[0][0]), parallel=False)
    ref = StereoFeatures(calibration(pairs[0][0]), parallel=False)
    plain = StereoFeatures(calibration(pairs[0][0]), parallel=False)

    def described_by_cv2(img, which=0):
        kp, _ = plain.keypoints(img, which)
        kps, _ = plain.detect(img, which)  # the same keypoints as cv2.KeyPoints
        kept, desc = uncapped().compute(img, kps) if kps else (kps, None)
        assert len(kept) == len(kps)
        return kp, desc

    ref.keypoints = described_by_cv2
    for left, right in pairs:
        a, b = mine(left, right), ref(left, right)
        assert len(a) > 100  # textured pairs: hundreds of stereo points
        for name in ("uv", "desc", "xyz", "level", "size", "response"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_the_rbrief_pairs_are_refused_when_the_probes_do_not_fix_them(monkeypatch):
    """A bit whose probes no point pair explains (here: always 1) is an error, not a guess."""
    probe = orbk._probe_bits

    def contradicted(background, impulse):
        bits, values = probe(background, impulse)
        bits[:, 5] = True
        return bits, values

    monkeypatch.setattr(orbk, "_pairs", None)
    monkeypatch.setattr(orbk, "_probe_bits", contradicted)
    with pytest.raises(RuntimeError, match="bit 5: 0 point pairs"):
        orbk.rbrief_pairs()


def test_the_kernels_refuse_positions_they_would_read_outside_the_image():
    img = np.zeros((40, 40), np.uint8)
    with pytest.raises(ValueError, match="edge"):
        orbk.harris_responses(img, np.array([[2, 20]], np.int32))
    with pytest.raises(ValueError, match="edge"):
        orbk.ic_angles(img, np.array([[20, 30]], np.int32))
    with pytest.raises(ValueError, match="edge"):
        orbk.descriptors(img, np.array([[20, 21]], np.int32), np.zeros(1, np.float32))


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
    if fill is not None or min(shape) <= 2 * orbk.EDGE_PX:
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


KERNEL_RUN = """
import sys
import numpy as np
import orb
img = np.arange(100 * 100, dtype=np.uint32).reshape(100, 100) * 2654435761 % 251
img = img.astype(np.uint8)
xy = np.array([[40, 50], [60, 35]], np.int32)
print(orb.harris_responses(img, xy).tolist(), orb.ic_angles(img, xy).tolist())
"""


def run_kernels(where, env_extra: dict) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(where), **env_extra}
    env.pop("NUMBA_CACHE_DIR", None)
    return subprocess.Popen([sys.executable, "-c", KERNEL_RUN], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_the_kernels_run_where_numba_cannot_cache_and_when_compiled_by_two_at_once(tmp_path):
    """A package directory numba cannot write and no user cache directory (numba refuses
    caching: the kernels are compiled in the process), and two processes compiling the same
    fresh kernels at once (``vtr`` subprocesses do): the same numbers every time."""
    (tmp_path / "ro").mkdir()
    shutil.copy(orbk.__file__, tmp_path / "ro" / "orb.py")
    (tmp_path / "ro" / "__pycache__").write_text("a file where numba's cache folder would be")
    (tmp_path / "par").mkdir()
    shutil.copy(orbk.__file__, tmp_path / "par" / "orb.py")
    blocked = str(tmp_path / "ro" / "__pycache__" / "cache")  # under a file: not creatable
    runs = [run_kernels(tmp_path / "ro", {"XDG_CACHE_HOME": blocked, "HOME": blocked}),
            run_kernels(tmp_path / "par", {}), run_kernels(tmp_path / "par", {})]
    outs = [p.communicate(timeout=120) for p in runs]
    assert [p.returncode for p in runs] == [0, 0, 0], [err for _, err in outs]
    assert (tmp_path / "par" / "__pycache__").is_dir()  # cached where it could be
    img = (np.arange(100 * 100, dtype=np.uint32).reshape(100, 100) * 2654435761 % 251)
    xy = np.array([[40, 50], [60, 35]], np.int32)
    here = (f"{orbk.harris_responses(img.astype(np.uint8), xy).tolist()} "
            f"{orbk.ic_angles(img.astype(np.uint8), xy).tolist()}\n")
    assert [out for out, _ in outs] == [here] * 3
