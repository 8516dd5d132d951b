"""`vtr export path`: the exported truth is the log's, 3-D, in the estimate's frame and origin,
and the taught path's truth goes beside it (issue 26, defect 3). Checked with evo against
KITTI's own poses.txt."""

import json
import shutil

import numpy as np
import pytest

from tests.helpers.cli import vtr
from tests.helpers.paths import shared
from vtr_cli.store.mapstore import load_map

STAMP_ORIGIN_NS = 1_000_000_000  # vtr convert kitti's first stamp, then 10 Hz
evo_io = pytest.importorskip("evo.tools.file_interface")


def _poses_txt(folder, rows):
    """poses.txt's rows (camera in the first camera's frame) as 4x4 matrices and stamps."""
    P = np.loadtxt(folder / "poses.txt").reshape(-1, 3, 4)
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :] = P[rows]
    return np.array([(STAMP_ORIGIN_NS + round(i * 1e8)) / 1e9 for i in rows]), T


def _ape(ref, est) -> float:
    """evo's APE (translation, no alignment: the frames must agree), RMSE in m."""
    from evo.core import sync
    from evo.core.metrics import APE, PoseRelation, StatisticsType

    ref, est = sync.associate_trajectories(ref, est)
    ape = APE(PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(StatisticsType.rmse))


def _trajectory(stamps, T):
    from evo.core.trajectory import PoseTrajectory3D

    return PoseTrajectory3D(poses_se3=list(T), timestamps=np.asarray(stamps))


@pytest.fixture(scope="module")
def turn(tmp_path_factory):
    """kitti-05-turn: a map of its even frames, trial 1 on its odd frames."""
    from vtr_cli.commands.convert import ConvertConfig, convert
    from vtr_cli.commands.repeat import RepeatConfig, repeat
    from vtr_cli.commands.teach import TeachConfig, teach

    src = shared("kitti-05-turn")
    d = tmp_path_factory.mktemp("turn")
    convert(ConvertConfig("kitti", src, d / "even.mcap", every=2))
    convert(ConvertConfig("kitti", src, d / "odd.mcap", first=1, every=2))
    teach(TeachConfig(map_dir=d / "m", log=d / "even.mcap"))
    repeat(RepeatConfig(map_dir=d / "m", log=d / "odd.mcap", trial=1, experiences=0))
    return src, d / "m"


# the exported truth is poses.txt re-expressed: only its 9-digit text and the quaternion
# round trip differ, micrometres; 1 mm leaves room for them and nothing else
SAME_M = 1e-3


@pytest.mark.parametrize("frame", ["camera", "base_link"])
def test_the_trials_truth_is_poses_txt_in_the_estimates_frame(turn, tmp_path, frame):
    src, m = turn
    out = tmp_path / "t1.tum"
    p = vtr("export", "path", "--map", m, "--trial", 1, "--format", "tum", "--frame", frame,
            "--out", out, "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    est = evo_io.read_tum_trajectory_file(out)
    true = evo_io.read_tum_trajectory_file(res["true_out"])
    stamps, P = _poses_txt(src, list(range(1, 60, 2)))
    if frame == "base_link":  # poses.txt's camera poses as base_link in the map frame
        vmap = load_map(m)
        T_bc = np.asarray(vmap.info.camera["T_base_camera"], dtype=float).reshape(4, 4)
        P = np.array([vmap.vertices.T_map_vertex(0) @ T_bc @ T @ np.linalg.inv(T_bc)
                      for T in P])
    ref = _trajectory(stamps, P)
    # 3-D: the route climbs (poses.txt's camera y falls by about 0.95 m), so its z is kept
    assert np.ptp(true.positions_xyz[:, 2 if frame == "base_link" else 1]) > 0.5
    assert abs(_ape(true, est) - _ape(ref, est)) < SAME_M
    assert _ape(ref, true) < SAME_M


def test_the_taught_paths_truth_is_exported_too(turn, tmp_path):
    src, m = turn
    out = tmp_path / "taught.tum"
    p = vtr("export", "path", "--map", m, "--format", "tum", "--frame", "camera", "--out", out,
            "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["true_out"] and res["true_poses"] == res["poses"]
    taught = evo_io.read_tum_trajectory_file(out)
    true = evo_io.read_tum_trajectory_file(res["true_out"])
    stamps, P = _poses_txt(src, list(range(0, 60, 2)))
    ref = _trajectory(stamps, P)
    assert _ape(ref, true) < SAME_M
    assert abs(_ape(true, taught) - _ape(ref, taught)) < SAME_M


def test_a_copy_of_the_map_exports_the_same_truth(turn, tmp_path):
    """The truth is read from the logs the map and the trial name, wherever the map lies."""
    _, m = turn
    m2 = shutil.copytree(m, tmp_path / "m2")
    p = vtr("export", "path", "--map", m2, "--trial", 1, "--format", "tum", "--out",
            tmp_path / "t.tum", "--json")
    assert p.returncode == 0 and json.loads(p.stdout)["true_poses"] > 0, p.stderr
