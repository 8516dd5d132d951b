"""Relocalization against taught keyframes, checked against simulator truth."""

import math

import numpy as np

from tests.conftest import SMALL_SCENARIO
from vtr_cli.geometry import planar_errors
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import detect_stereo, resolve_calibration
from vtr_cli.sim.camera import StereoCamera, World
from vtr_cli.sim.route import build_route
from vtr_cli.sim.scenario import parse_scenario
from vtr_cli.store.mapstore import load_map
from vtr_cli.teach import camera_extrinsic
from vtr_cli.vision.features import StereoFeatures
from vtr_cli.vision.reloc import Relocalizer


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
        assert r is not None and r.inliers >= 30
        assert abs(r.vertex - v) <= 1
        # the truth relative to the vertex it chose (v or a neighbour), from the teach pass's
        # ground truth at that vertex's stamp: independent of the VO's drift
        e = planar_errors(x, y, yawv + dyaw, *truth[int(vmap.vertices.stamp_ns[r.vertex])])
        lateral.append(r.errors.lateral_error_m - e.lateral_error_m)
        heading.append(math.degrees(r.errors.heading_error_rad - e.heading_error_rad))
    assert len(lateral) >= 8
    assert np.median(np.abs(lateral)) < 0.02
    assert np.median(np.abs(heading)) < 0.3
