import math

import cv2
import numpy as np
import pytest

from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.sim.camera import StereoCamera, World
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import parse_scenario


@pytest.fixture(scope="module")
def camera():
    sc = parse_scenario(SMALL_SCENARIO)
    return StereoCamera(World(build_route(sc.segments), sc.world), sc.camera), sc


def test_render_is_deterministic_and_textured(camera):
    cam, sc = camera
    a = cam.render_pair(1.0, 0.0, 0.0)
    b = cam.render_pair(1.0, 0.0, 0.0)
    assert a[0].shape == (sc.camera.height, sc.camera.width)
    np.testing.assert_array_equal(a[0], b[0])
    assert len(cv2.ORB_create(1000).detect(a[0], None)) > 500


def test_pass_exposure_and_noise_change_pixels_not_geometry(camera):
    cam, _ = camera
    clean = cam.render_pair(1.0, 0.0, 0.0)[0]
    noisy = cam.render_pair(1.0, 0.0, 0.0, np.random.default_rng(3), gain=1.1, offset=-5.0)[0]
    diff = noisy.astype(int) - clean.astype(int)
    assert 0 < np.abs(diff).mean() < 25
    assert np.corrcoef(noisy.ravel(), clean.ravel())[0, 1] > 0.95


def test_stereo_geometry_triangulates_the_ground(camera):
    """Matched features in the lower image triangulate onto the ground plane z = 0."""
    cam, sc = camera
    p = sc.camera
    left, right = cam.render_pair(1.0, 0.0, 0.0)
    orb = cv2.ORB_create(2000)
    kl, dl = orb.detectAndCompute(left, None)
    kr, dr = orb.detectAndCompute(right, None)
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(dl, dr)
    K = p.K
    heights = []
    for m in matches:
        (ul, vl), (ur, vr) = kl[m.queryIdx].pt, kr[m.trainIdx].pt
        d = ul - ur
        if abs(vl - vr) > 1.0 or d < 1.0 or vl < 0.8 * p.height:
            continue
        z = p.fx_px * p.baseline_m / d
        ray = np.array([(ul - K[0, 2]) / p.fx_px * z, (vl - K[1, 2]) / p.fx_px * z, z])
        in_base = p.R_optical_base().T @ ray + p.camera_in_base("left")
        heights.append(in_base[2])
    assert len(heights) > 30
    assert abs(np.median(heights)) < 0.02


def test_an_offset_pose_sees_the_same_world(camera):
    """Features match between the teach pose and a repeat pose 0.3 m to the side."""
    cam, _ = camera
    a = cam.render_pair(1.0, 0.0, 0.0)[0]
    b = cam.render_pair(1.0, 0.3, math.radians(3.0))[0]
    orb = cv2.ORB_create(1500)
    ka, da = orb.detectAndCompute(a, None)
    kb, db = orb.detectAndCompute(b, None)
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(da, db)
    pa = np.float32([ka[m.queryIdx].pt for m in matches])
    pb = np.float32([kb[m.trainIdx].pt for m in matches])
    _, inliers = cv2.findFundamentalMat(pa, pb, cv2.FM_RANSAC, 1.0, 0.999)
    assert int(inliers.sum()) > 150
