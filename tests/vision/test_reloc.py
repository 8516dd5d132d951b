"""Relocalization against taught keyframes, checked against simulator truth."""

import math

import numpy as np
import pytest

from tests.helpers.scenarios import SMALL_SCENARIO
from tests.helpers.vision import synthetic_map
from vtr_cli.commands.teach import camera_extrinsic
from vtr_cli.geometry import planar_errors
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import detect_stereo, resolve_calibration
from vtr_cli.sim.camera import StereoCamera, World
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import parse_scenario
from vtr_cli.store.mapstore import load_map
from vtr_cli.vision.features import StereoFeatures
from vtr_cli.vision.reloc import MIN_INLIERS, Relocalizer


def test_offset_views_relocalize_to_the_true_errors(sim_teach):
    taught = sim_teach
    sc = parse_scenario(SMALL_SCENARIO)
    log = Log(taught / "teach.mcap")
    topics = detect_stereo(log)
    cal = resolve_calibration(log, topics)
    T_base_cam, _ = camera_extrinsic(log, "stereo_left_optical", None)
    vmap = load_map(taught / "map")
    truth = {}
    for m in log.messages(["/ground_truth/pose"]):
        p, q = m.msg.pose.position, m.msg.pose.orientation
        truth[m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec] = (
            p.x, p.y, math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y ** 2 + q.z ** 2)))
    camera = StereoCamera(World(build_route(sc.segments), sc.world), sc.camera)
    features = StereoFeatures(cal)
    reloc = Relocalizer(vmap, cal, T_base_cam)
    rng = np.random.default_rng(4)
    lateral, heading = [], []
    for v in range(5, len(vmap.vertices) - 5, 4):
        xv, yv, yawv = truth[int(vmap.vertices.stamp_ns[v])]
        lon, lat, dyaw = rng.uniform(-0.1, 0.1), rng.uniform(-0.4, 0.4), rng.uniform(-0.06, 0.06)
        x = xv + lon * math.cos(yawv) - lat * math.sin(yawv)
        y = yv + lon * math.sin(yawv) + lat * math.cos(yawv)
        left, right = camera.render_pair(x, y, yawv + dyaw, rng, 1.05, 4.0)
        r = reloc.localize(features(left, right), v)
        assert r is not None and r.inliers >= MIN_INLIERS
        # the truth relative to the vertex it chose (v or a neighbour), from the teach pass's
        # ground truth at that vertex's stamp: independent of the VO's drift
        e = planar_errors(x, y, yawv + dyaw, *truth[int(vmap.vertices.stamp_ns[r.vertex])])
        lateral.append(r.errors.lateral_error_m - e.lateral_error_m)
        heading.append(math.degrees(r.errors.heading_error_rad - e.heading_error_rad))
    assert len(lateral) >= 8
    assert np.median(np.abs(lateral)) < 0.02
    assert np.median(np.abs(heading)) < 0.3


# world_T_body of EuRoC V1_01_easy img_0..3 (w, x, y, z; m), from ../shared/data/README.md
EUROC_TRUTH = [((0.338337, 0.608466, -0.535476, 0.478082), (1.573832, 2.023348, 1.738755)),
               ((0.478634, 0.415595, -0.700197, 0.328505), (1.872115, 1.786064, 1.586159)),
               ((0.3394, -0.672895, -0.492724, -0.435018), (-0.662997, -0.495046, 1.347300)),
               ((0.39266, -0.590667, -0.58023, -0.400326), (-0.345638, -0.501712, 1.320441))]


def euroc_truth(i):
    """EuRoC's world_T_body of revisit image i (4x4)."""
    from vtr_cli.geometry import rotation_from_quat

    (w, x, y, z), t = EUROC_TRUTH[i]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotation_from_quat(x, y, z, w), t
    return T


def rotation_deg(R):
    """The angle of a rotation matrix, degrees."""
    return math.degrees(math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def euroc_relocalize(tmp_path, query, vertex):
    """The query image relocalized by vtr against a two-vertex map of img_0's and img_2's
    keyframes (written with vtr's own writer, posed by EuRoC's truth): the result, in the body
    frame."""
    import cv2

    from tests.helpers.paths import shared
    from vtr_cli.logs.calib import Rectifier, euroc_camera, load_calibration
    from vtr_cli.model.keyframe import Keyframe
    from vtr_cli.model.vertices import Vertices
    from vtr_cli.store.mapstore import new_map_info, write_map

    src = shared("euroc-revisit")
    cal = load_calibration([src / "sensorLeft.yaml", src / "sensorRight.yaml"])
    T_body_cam = euroc_camera(src / "sensorLeft.yaml")[1].copy()
    T_body_cam[:3, :3] = T_body_cam[:3, :3] @ cal.left.R.T  # into the rectified left camera
    rectify, features = Rectifier(cal), StereoFeatures(cal)

    def points(i):
        return features(*rectify(*(cv2.imread(str(src / f"{s}_img_{i}.png"), 0)
                                   for s in ("left", "right"))))

    keyframes = []
    for i in (0, 2):  # the match images are the map's two vertices
        p = points(i)
        xyz = (T_body_cam[:3, :3] @ p.xyz.T).T + T_body_cam[:3, 3]
        keyframes.append(Keyframe.from_points(p, xyz))
    vertices = Vertices.from_poses([1, 2], [0.0, 1.0], [euroc_truth(0), euroc_truth(2)])
    write_map(tmp_path / "m", new_map_info({"kind": "test"}, vertices, 0.2, 3.5), vertices,
              keyframes=keyframes)
    reloc = Relocalizer(load_map(tmp_path / "m"), cal, T_body_cam)
    return reloc.localize(points(query), vertex, neighbours=0)


@pytest.mark.parametrize("query, vertex, match", [
    pytest.param(1, 0, 0, marks=pytest.mark.xfail(
        strict=True, reason="the reference pose, not vtr: vtr's rotation is 1.9 deg from "
        "EuRoC's (5.5 cm), but within 0.04-0.7 deg of essential matrices that share nothing "
        "with vtr's stereo (SIFT or ORB, each raw camera alone, 5-point on undistorted "
        "points: left / right 2.3 / 2.2 deg from the reference and 0.19 deg from each other; "
        "test_euroc_revisit_rotation_agrees_with_an_independent_essential_matrix). The "
        "rotation's angle agrees with the reference's within 0.2 deg (37.7 / 37.4 vs 37.5), "
        "its axis is 3 deg off; one fixed 11 deg frame rotation of the reference explains "
        "both pairs' rotations to 0.2 deg and halves both translation directions' 6-7 deg: "
        "a frame / extrinsic mismatch of the reference poses, not match noise (they are "
        "Kimera-VIO's test poses, which its source calls 'the VIO estimate' and its own tests "
        "hold to 0.055 rad)")),
    (3, 1, 2)])
def test_euroc_revisits_relocalize_to_the_ground_truth(tmp_path, query, vertex, match):
    """The query image relocalizes against its match image's keyframe; the relative body pose
    is compared with EuRoC's truth."""
    r = euroc_relocalize(tmp_path, query, vertex)
    assert r is not None and r.inliers >= MIN_INLIERS
    error = (np.linalg.inv(np.linalg.inv(euroc_truth(match)) @ euroc_truth(query))
             @ r.T_vertex_base)
    # issue 12's bound for the EuRoC revisits (img_1 is 0.41 m and 37.5 deg from its match,
    # 98 s apart; img_3 0.5 s)
    assert np.linalg.norm(error[:3, 3]) <= 0.05 and rotation_deg(error[:3, :3]) <= 1.0


def test_euroc_revisit_rotation_agrees_with_an_independent_essential_matrix(tmp_path):
    """img_1 against img_0: vtr's relocalized rotation against one that shares nothing with
    vtr's stereo, rectification or pose solve: SIFT on the raw left images, a mutual ratio
    test, undistorted normalized points, the 5-point essential matrix (USAC) and its pose,
    through the left camera's T_BS into the body frame. They agree within issue 12's 1 deg, and both
    are more than that from the reference pose, so the xfail above is the reference's."""
    import cv2

    from tests.helpers.paths import shared
    from vtr_cli.logs.calib import euroc_camera

    src = shared("euroc-revisit")
    camera, T_BS = euroc_camera(src / "sensorLeft.yaml")
    sift = cv2.SIFT_create()
    (k0, d0), (k1, d1) = (sift.detectAndCompute(cv2.imread(str(src / f"left_img_{i}.png"), 0),
                                                None) for i in (0, 1))
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    back = {m.queryIdx: m.trainIdx for m in matcher.match(d1, d0)}
    good = [m for m, n in matcher.knnMatch(d0, d1, k=2)
            if m.distance < 0.8 * n.distance and back.get(m.trainIdx) == m.queryIdx]
    n0, n1 = (cv2.undistortPoints(np.float64([k[i].pt for i in idx]).reshape(-1, 1, 2),
                                  camera.K, camera.D).reshape(-1, 2)
              for k, idx in ((k0, [m.queryIdx for m in good]), (k1, [m.trainIdx for m in good])))
    # USAC_ACCURATE: GC-RANSAC with local optimization and a final least-squares polish
    # (plain RANSAC's minimal-sample pose is 0.5 deg noisier here)
    E, mask = cv2.findEssentialMat(n0, n1, np.eye(3), cv2.USAC_ACCURATE, 0.9999,
                                   1.0 / camera.K[0, 0])  # 1 px
    inliers, R_c1_c0, _, _ = cv2.recoverPose(E, n0, n1, np.eye(3), mask=mask)
    assert inliers >= 100  # hundreds of SIFT matches on a textured room; the 5 points need few
    R_essential = T_BS[:3, :3] @ R_c1_c0.T @ T_BS[:3, :3].T  # body_0 R body_1
    r = euroc_relocalize(tmp_path, 1, 0)
    assert r is not None and r.inliers >= MIN_INLIERS
    R_truth = (np.linalg.inv(euroc_truth(0)) @ euroc_truth(1))[:3, :3]
    assert rotation_deg(R_essential.T @ r.T_vertex_base[:3, :3]) <= 1.0
    assert rotation_deg(R_essential.T @ R_truth) > 1.0


def test_kitti_odd_frames_relocalize_against_the_even_frames_map(tmp_path):
    """Teach on KITTI's even frames, relocalize each odd frame against the vertices either
    side of it: the path errors agree with poses.txt (the truth to the vertex chosen) within
    issue 12's 3 cm and 0.2 deg median. Frames are 0.6 m from their nearest vertex."""
    import cv2

    from tests.helpers.paths import shared
    from vtr_cli.commands.convert import ConvertConfig, convert
    from vtr_cli.commands.teach import TeachConfig, teach
    from vtr_cli.logs.calib import load_calibration

    src = shared("kitti-straight")
    convert(ConvertConfig("kitti", src, tmp_path / "even.mcap", first=0, every=2))
    teach(TeachConfig(map_dir=tmp_path / "m", log=tmp_path / "even.mcap"))
    vmap = load_map(tmp_path / "m")
    lefts, rights = sorted((src / "image_l").iterdir()), sorted((src / "image_r").iterdir())
    cal = load_calibration([src / "calib.txt"], 1226, 370)
    log = Log(tmp_path / "even.mcap")
    T_base_cam, _ = camera_extrinsic(log, "stereo_left_optical", None)
    reloc, features = Relocalizer(vmap, cal, T_base_cam), StereoFeatures(cal)
    gt = np.loadtxt(src / "poses.txt").reshape(-1, 3, 4)

    def base(i):  # base_link (REP 103, at the left camera) of frame i in frame 0's
        T = np.vstack([gt[i], [0, 0, 0, 1]])
        return T_base_cam @ T @ np.linalg.inv(T_base_cam)

    lateral, heading = [], []
    for i in range(1, len(gt) - 1, 2):
        pts = features(cv2.imread(str(lefts[i]), 0), cv2.imread(str(rights[i]), 0))
        r = reloc.localize(pts, i // 2)
        assert r is not None and r.inliers >= MIN_INLIERS
        T = np.linalg.inv(base(2 * r.vertex)) @ base(i)
        e = planar_errors(T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0]), 0.0, 0.0, 0.0)
        lateral.append(r.errors.lateral_error_m - e.lateral_error_m)
        heading.append(math.degrees(r.errors.heading_error_rad - e.heading_error_rad))
    assert len(lateral) == 25
    assert np.median(np.abs(lateral)) <= 0.03 and np.median(np.abs(heading)) <= 0.2


def test_relocalization_is_gated_by_the_distance_to_the_vertex_and_the_prior(tmp_path):
    """Issue 12 defect 2: any pose with enough inliers was accepted, however far from the
    vertex it was matched to or from where the robot was predicted to be."""
    from tests.helpers.vision import CAL, SINGLES, T_world_cam, frame
    from vtr_cli.model.localization import MAX_PRIOR_JUMP_M
    from vtr_cli.vision.reloc import MAX_OFFSET_M

    vmap, T_base_cam = synthetic_map(tmp_path)
    reloc = Relocalizer(vmap, CAL, T_base_cam, neighbours=0)
    near = reloc.localize(frame(T_world_cam(1, 1.0), SINGLES), 0)  # 1 m ahead of vertex 0
    assert near is not None and near.T_vertex_base[0, 3] == pytest.approx(1.0, abs=1e-3)
    # a view MAX_OFFSET_M + 1 m ahead matches as well, but is no pose near vertex 0
    far = frame(T_world_cam(1, MAX_OFFSET_M + 1.0), SINGLES)
    assert reloc.against(far, vmap.keyframes[0], 0) is not None
    assert reloc.localize(far, 0) is None
    # with a prediction: within MAX_PRIOR_JUMP_M of it accepted, beyond refused
    prior = np.eye(4)
    prior[0, 3] = 1.0 - 0.5 * MAX_PRIOR_JUMP_M
    assert reloc.localize(frame(T_world_cam(1, 1.0), SINGLES), 0, prior=prior) is not None
    prior[0, 3] = 1.0 + 1.5 * MAX_PRIOR_JUMP_M
    assert reloc.localize(frame(T_world_cam(1, 1.0), SINGLES), 0, prior=prior) is None


def test_relocalization_counts_each_landmark_once(tmp_path):
    """Issue 12 defect 3: several features matching one landmark inflated the inlier count.
    The query holds every feature twice (duplicated rows): the count stays the landmarks'."""
    from tests.helpers.vision import CAL, SINGLES, T_world_cam, frame
    from vtr_cli.vision.features import StereoPoints

    vmap, T_base_cam = synthetic_map(tmp_path)
    reloc = Relocalizer(vmap, CAL, T_base_cam, neighbours=0)
    q = frame(T_world_cam(1, 1.0), SINGLES)
    once = reloc.localize(q, 0)
    twice = StereoPoints(*(np.concatenate([a, a]) for a in (q.uv, q.desc, q.xyz, q.level,
                                                              q.size, q.response)))
    doubled = reloc.localize(twice, 0)
    assert once is not None and doubled is not None
    assert doubled.inliers == once.inliers <= len(q)
