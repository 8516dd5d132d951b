"""Teach from stereo logs: VO accuracy on simulator truth, KITTI and EuRoC, the keyframe map
format, --odometry and path export."""

import math
from dataclasses import replace

import numpy as np
import pytest

from tests.helpers.logs import truth_at
from tests.helpers.marks import full_only
from tests.helpers.paths import shared
from vtr_cli.commands.convert import ConvertConfig, convert
from vtr_cli.commands.export_path import ExportConfig, export_path
from vtr_cli.commands.record import RecordConfig, record
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import StereoStream, detect_stereo, resolve_calibration
from vtr_cli.store.mapstore import load_map, write_map
from vtr_cli.vision.vo import StereoVO


@pytest.fixture
def sim_log(sim_teach):
    return sim_teach / "teach.mcap"


# the simulator renders both images with one exact camera model: its disparities have no offset,
# and the VO's estimate must stay within 0.1 px, the offset that moves a landmark of 20 px
# disparity (the simulator's ~5 m) 0.5 %, the bar for the simulator's drift
SIM_OFFSET_PX = 0.1


def test_vo_drift_on_simulator_truth(sim_log, sim_teach, sim_teach_result):
    res = sim_teach_result  # the shared map's teach
    assert res.vo_failures == 0 and res.frames > 200
    assert abs(res.disparity_offset_px) < SIM_OFFSET_PX  # measured +0.04 px
    vmap = load_map(sim_teach / "map")
    assert vmap.info.disparity_offset_px == res.disparity_offset_px  # what repeat applies
    v = vmap.vertices
    truth = truth_at(sim_log, v.stamp_ns)
    est = [v.T_map_vertex(i) for i in range(len(v))]
    dist = sum(np.linalg.norm(truth[i + 1][:3, 3] - truth[i][:3, 3]) for i in range(len(v) - 1))
    assert dist == pytest.approx(9.0, abs=0.5)
    err = np.linalg.norm(est[-1][:3, 3] - truth[-1][:3, 3])
    assert err < 0.01 * dist  # measured: 0.4 % over this 9 m route
    yaw_err = math.degrees(math.atan2(est[-1][1, 0], est[-1][0, 0])
                           - math.atan2(truth[-1][1, 0], truth[-1][0, 0]))
    assert abs(yaw_err) < 0.5
    # vertices every 0.2 m or 3.5 deg of the VO path, all tracked, with keyframes
    ds = np.diff(v.distance_m)
    assert np.all(ds < 0.3)
    kf = vmap.keyframes[len(v) // 2]
    assert len(kf) > 100 and kf.desc.shape[1] == 32
    assert np.abs(np.median(kf.xyz[:, 2])) < 1.0  # landmarks on the ground, near z = 0


def test_keyframe_map_round_trips_exactly(sim_teach, tmp_path):
    a = load_map(sim_teach / "map")  # taught from the log (read only)
    kfs = [a.keyframes[i] for i in range(len(a.vertices))]
    write_map(tmp_path / "b", a.info, a.vertices, keyframes=kfs)
    b = load_map(tmp_path / "b")
    # a's keyframes are stored raw (offset 0) and read at the map's offset; written again as
    # read, b records that they are at it: the same keyframes, read without a move
    assert a.info.keyframes["disparity_offset_px"] == 0.0
    assert b.info.keyframes["disparity_offset_px"] == a.info.disparity_offset_px
    assert b.info == replace(a.info, keyframes={**a.info.keyframes,
                                                "disparity_offset_px": a.info.disparity_offset_px})
    for name in ("x_m", "y_m", "z_m", "qx", "qy", "qz", "qw", "distance_m", "stamp_ns",
                 "tracked"):
        np.testing.assert_array_equal(getattr(b.vertices, name), getattr(a.vertices, name))
    assert all(b.keyframes[i] == kfs[i] for i in range(len(kfs)))


def test_keyframes_are_written_out_while_teach_runs(sim_log, tmp_path):
    """Issue 12 defect 6: teach kept every keyframe in memory to the end. Now each full block
    is on disk in the staged map while teach still runs (vertices every 3 cm: over two
    blocks of 64 on the 9 m route), and the map reads back whole."""
    from vtr_cli.params import TeachParams
    from vtr_cli.store.atomic import temp_prefix
    from vtr_cli.store.keyframes import BLOCK_SIZE, KEYFRAMES_DIR

    seen = []

    def progress(done, total):
        staged = list(tmp_path.glob(f"{temp_prefix('m')}*/{KEYFRAMES_DIR}/block_*.npz"))
        seen.append(len(staged))

    res = teach(TeachConfig(map_dir=tmp_path / "m", log=sim_log, progress=progress,
                            teach=TeachParams(vertex_spacing_m=0.03)))
    assert res.vertices > 2 * BLOCK_SIZE
    assert max(seen) == res.vertices // BLOCK_SIZE  # the full blocks, before the end
    assert seen[0] == 0 and not list(tmp_path.glob(f"{temp_prefix('m')}*"))
    vmap = load_map(tmp_path / "m")
    assert all(len(vmap.keyframes[i]) > 0 for i in range(len(vmap.vertices)))


def test_teach_from_wheel_odometry(sim_log, tmp_path):
    res = teach(TeachConfig(map_dir=tmp_path / "m", log=sim_log, odometry_topic="/odom"))
    v = load_map(tmp_path / "m").vertices
    truth = truth_at(sim_log, v.stamp_ns)
    err = np.linalg.norm(v.T_map_vertex(len(v) - 1)[:3, 3] - truth[-1][:3, 3])
    assert res.vertices > 30 and 0.0 < err < 0.05 * res.distance_m  # wheel odometry drifts


def kitti_teach(tmp_path, src, **teach_args):
    """Teach the KITTI folder ``src``; (result, taught camera poses, poses.txt), KITTI format."""
    convert(ConvertConfig("kitti", src, tmp_path / "k.mcap"))
    res = teach(TeachConfig(map_dir=tmp_path / "m", log=tmp_path / "k.mcap", **teach_args))
    export_path(ExportConfig(tmp_path / "m", "kitti", "camera", tmp_path / "est.txt"))
    est = np.loadtxt(tmp_path / "est.txt").reshape(-1, 3, 4)
    gt = np.loadtxt(src / "poses.txt").reshape(-1, 3, 4)
    return res, est, gt


def end_drift(est, gt) -> tuple[float, float]:
    """End position error over the distance travelled (fraction), end heading error (deg):
    the yaw about the camera's y axis (down; KITTI's cameras look level)."""
    travelled = np.sum(np.linalg.norm(np.diff(gt[:, :, 3], axis=0), axis=1))
    drift = np.linalg.norm(est[-1, :, 3] - gt[-1, :, 3]) / travelled
    yaw = math.degrees(math.atan2(est[-1, 0, 2], est[-1, 2, 2])
                       - math.atan2(gt[-1, 0, 2], gt[-1, 2, 2]))
    return float(drift), abs((yaw + 180) % 360 - 180)


def path_length(poses) -> float:
    """The length (m) of a path of KITTI poses (N x 3 x 4)."""
    return float(np.sum(np.linalg.norm(np.diff(poses[:, :, 3], axis=0), axis=1)))


@pytest.mark.parametrize("name", ["kitti-straight", "kitti-05-turn"])
def test_kitti_taught_path_against_poses(tmp_path, name):
    """Issue 12's bar on every real KITTI sequence here: no VO failure, end drift within 1 %
    of the distance and heading within 1 deg of poses.txt, and the path's length within the
    same 1 % (the scale part of the drift: the turn's path was 1.6 % long, its end 1.08 % off,
    while the VO took the disparities as measured). Both rigs' disparities read short by more
    than the simulator's exact calibration ever shows (test_vo_drift_on_simulator_truth)."""
    src = shared(name)
    res, est, gt = kitti_teach(tmp_path, src)
    assert res.vo_failures == 0 and res.frames == len(gt)
    assert est.shape == gt.shape  # one vertex per frame: KITTI moves 0.35-1.2 m a frame
    drift, heading = end_drift(est, gt)
    assert drift <= 0.01 and heading < 1.0
    assert abs(path_length(est) / path_length(gt) - 1) <= 0.01
    assert res.disparity_offset_px > SIM_OFFSET_PX
    assert (tmp_path / "est.times.txt").is_file()


def kitti_with_blank_frames(tmp_path, name, blank):
    """A copy of a KITTI folder (in tmp_path) whose left images ``blank`` are black."""
    import shutil

    import cv2

    src, dst = shared(name), tmp_path / name
    for sub in ("image_l", "image_r"):
        (dst / sub).mkdir(parents=True)
        for k, f in enumerate(sorted((src / sub).iterdir())):
            if sub == "image_l" and k in blank:
                cv2.imwrite(str(dst / sub / f.name), np.zeros_like(cv2.imread(str(f), 0)))
            else:
                shutil.copyfile(f, dst / sub / f.name)
    for f in ("calib.txt", "poses.txt"):
        shutil.copyfile(src / f, dst / f)
    return dst


def test_a_blank_frame_costs_one_frame_not_two(tmp_path):
    """Issue 12 defect 4: the failed frame became the reference, so the next one failed too.
    Vertices every 2 m (frames are 1.2 m apart): the vertex after the gap is not tracked
    (defect 6: the flag recorded only the frame a vertex was cut on)."""
    from vtr_cli.datasets.kitti import STAMP_ORIGIN_NS
    from vtr_cli.params import TeachParams

    src = kitti_with_blank_frames(tmp_path, "kitti-straight", {20})
    res, est, gt = kitti_teach(tmp_path, src, teach=TeachParams(vertex_spacing_m=2.0))
    assert res.vo_failures == 1
    v = load_map(tmp_path / "m").vertices
    frame = np.round((v.stamp_ns - STAMP_ORIGIN_NS) / 1e8).astype(int)
    gap = (frame[:-1] < 20) & (frame[1:] >= 20)  # the vertex cut at or after the blank frame
    np.testing.assert_array_equal(v.tracked, ~np.r_[False, gap])
    # the blank frame is posed by the prior, the next tracks against the last good keyframe:
    # the clean run's bound holds
    assert end_drift(est, gt[frame])[0] <= 0.01


def test_euroc_static_drift_under_a_centimetre(tmp_path):
    convert(ConvertConfig("euroc", shared("euroc-static"), tmp_path / "e.mcap"))
    log = Log(tmp_path / "e.mcap")
    topics = detect_stereo(log)
    cal = resolve_calibration(log, topics)
    assert cal.needs_rectification
    vo = StereoVO(cal)
    positions = [vo.process(f.left, f.right).T_world_cam[:3, 3].copy()
                 for f in StereoStream(log, topics, cal)]
    assert len(positions) == 30 and vo.failures == 0
    assert np.max(np.linalg.norm(np.array(positions) - positions[0], axis=1)) < 0.01


def test_a_parked_camera_cuts_no_vertex(tmp_path):
    """euroc-static: the camera moves under 3 mm. Vertices every 1 cm: the VO's jitter summed
    frame by frame (22 mm, issue 12 defect 6) cut vertices of a robot that never moved; the
    distance from the last vertex does not."""
    from vtr_cli.errors import LogError
    from vtr_cli.params import TeachParams

    convert(ConvertConfig("euroc", shared("euroc-static"), tmp_path / "e.mcap"))
    with pytest.raises(LogError, match="must move"):
        teach(TeachConfig(map_dir=tmp_path / "m", log=tmp_path / "e.mcap",
                          teach=TeachParams(vertex_spacing_m=0.01)))


def test_export_tum_and_refusals(sim_teach, tmp_path):
    res = export_path(ExportConfig(sim_teach / "map", "tum", "base_link", tmp_path / "p.tum"))
    rows = np.loadtxt(tmp_path / "p.tum")
    assert rows.shape == (res.poses, 8)
    np.testing.assert_allclose(rows[0, 1:], [0, 0, 0, 0, 0, 0, 1], atol=1e-9)
    assert np.all(np.diff(rows[:, 0]) > 0)
    from vtr_cli.errors import OutputExistsError

    with pytest.raises(OutputExistsError):
        export_path(ExportConfig(sim_teach / "map", "tum", "base_link", tmp_path / "p.tum"))


@full_only("test_vo_drift_on_simulator_truth (the small route, 1 % of distance)")
def test_vo_drift_on_experiment_one_at_ten_hertz(tmp_path):
    """The issue's bar on simulator logs: <= 0.5 % of distance, <= 0.5 deg of heading per 40 m."""
    from tests.helpers.paths import EXP1

    log = tmp_path / "exp1.mcap"
    record(RecordConfig(EXP1, log))
    res = teach(TeachConfig(map_dir=tmp_path / "m", log=log))
    assert res.vo_failures == 0
    v = load_map(tmp_path / "m").vertices
    truth = truth_at(log, v.stamp_ns)
    dist = sum(np.linalg.norm(truth[i + 1][:3, 3] - truth[i][:3, 3]) for i in range(len(v) - 1))
    est = v.T_map_vertex(len(v) - 1)
    err = np.linalg.norm(est[:3, 3] - truth[-1][:3, 3])
    yaw = math.degrees(math.atan2(est[1, 0], est[0, 0])
                       - math.atan2(truth[-1][1, 0], truth[-1][0, 0]))
    assert dist == pytest.approx(40.0, abs=1.0)
    assert err <= 0.005 * dist  # measured 0.21 %
    assert abs(yaw) <= 0.5  # measured 0.21 deg
    assert abs(res.disparity_offset_px) < SIM_OFFSET_PX  # measured -0.07 px


def test_a_map_taught_before_the_pixel_grid_placement_warns_on_repeat(sim_teach, tmp_path,
                                                                       caplog):
    """map.json says how keyframe positions were placed; a map without it (taught with
    OpenCV's x_l * 1.2^l, 0.1-0.36 px off at levels 1-3) still reads, and repeat tells the
    user to teach it again; a placement vtr does not know is refused."""
    import json
    import shutil

    from vtr_cli.errors import LogError, MapFormatError
    from vtr_cli.logs.stereo import StereoOptions
    from vtr_cli.loop.logsource import drive_log
    from vtr_cli.params import ControllerParams, IlcParams
    from vtr_cli.store.table import _canonical, _sha256
    from vtr_cli.vision.features import KEYPOINT_PLACEMENT

    doc = json.loads((sim_teach / "map" / "map.json").read_text())
    assert doc["keyframes"]["keypoint_placement"] == KEYPOINT_PLACEMENT

    def repeat_on(placement):
        m = tmp_path / f"map-{placement}"
        shutil.copytree(sim_teach / "map", m)
        kf = {k: v for k, v in doc["keyframes"].items() if k != "keypoint_placement"}
        if placement is not None:
            kf["keypoint_placement"] = placement
        new = {k: v for k, v in doc.items() if k != "sha256"} | {"keyframes": kf}
        (m / "map.json").write_text(json.dumps({**new, "sha256": _sha256(_canonical(new))}))
        vmap = load_map(m)
        caplog.clear()
        # the warning comes before the log is read: a missing log is enough to show it
        with pytest.raises(LogError):
            drive_log(vmap, tmp_path / "missing.mcap", StereoOptions(),
                      np.zeros(len(vmap.vertices)), ControllerParams(), IlcParams(),
                      max_yaw_rate_radps=1.0)
        return caplog.text

    assert "teach the map again" not in repeat_on(KEYPOINT_PLACEMENT)
    assert "teach the map again" in repeat_on(None)
    with pytest.raises(MapFormatError, match="keypoint_placement"):
        repeat_on("octave-scaled")
