"""A repeat on a log with /ground_truth/pose: the true errors computed (issue 17 item 3), strict
JSON (item 4), and the notice when one recorded pass is repeated as several trials."""

import json

import numpy as np
import pytest

from tests.helpers.cli import vtr
from vtr_cli.geometry import PoseSeries
from vtr_cli.sim.robot import STAMP_ORIGIN_NS
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import read_steps


def strict_json(text: str):
    """Parse as RFC 8259 does: NaN, Infinity are not JSON."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def test_true_errors_on_a_log_with_ground_truth(replay):
    d, sim_map, log_map, runs = replay
    assert runs[0].returncode == 0, runs[0].stderr
    out = strict_json(runs[0].stdout)
    for key in ("true_max_lateral_error_m", "true_max_heading_error_deg",
                "localization_error_p50_m", "localization_error_p99_m"):
        assert isinstance(out[key], float), key
    sim = read_steps(load_map(sim_map), 1)
    rep = read_steps(load_map(log_map), 1)
    sim["stamp_ns"] = STAMP_ORIGIN_NS + np.round(sim["time_s"] * 1e9).astype(np.int64)
    both = sim.merge(rep, on="stamp_ns", suffixes=("_sim", "_log"))
    same = both["vertex_sim"] == both["vertex_log"]
    assert same.mean() > 0.9
    # the simulator's true errors come from its state and the teach pass driven again; the
    # log's from the two logs' /ground_truth/pose (float64 poses at these stamps): the same
    # numbers to well under the 5 mm lateral noise of the scenario's localization
    d_lat = np.abs(both["true_lateral_error_m_sim"] - both["true_lateral_error_m_log"])[same]
    d_head = np.abs(both["true_heading_error_rad_sim"] - both["true_heading_error_rad_log"])[same]
    assert np.nanmax(d_lat) < 1e-3 and np.degrees(np.nanmax(d_head)) < 0.05
    assert out["true_max_lateral_error_m"] == pytest.approx(
        np.nanmax(np.abs(rep["true_lateral_error_m"])))


def test_the_same_log_twice_says_so_once(replay):
    _, _, _, runs = replay
    assert "is the log trial" not in runs[0].stderr
    assert runs[1].returncode == 0, runs[1].stderr
    assert runs[1].stderr.count("is the log trial 1 was repeated on") == 1
    a, b = strict_json(runs[0].stdout), strict_json(runs[1].stdout)
    assert a["max_lateral_error_m"] == b["max_lateral_error_m"]


def test_report_json_is_strict_json(replay, tmp_path):
    _, _, log_map, _ = replay
    p = vtr("report", "--map", log_map, "--out", tmp_path / "r", "--json")
    assert p.returncode == 0, p.stderr
    rows = strict_json(p.stdout)["trials"]
    assert [r["trial"] for r in rows] == [1, 2]
    summary = strict_json((log_map / "trials" / "0001" / "summary.json").read_text())
    assert summary["frames_lost"] == 0


@pytest.mark.parametrize("fmt", ["tum", "kitti", "csv"])
def test_trial_export_reads_back_in_evo(replay, tmp_path, fmt):
    """`vtr export path --trial`: the trial's estimate and its truth, in files evo reads."""
    evo_io = pytest.importorskip("evo.tools.file_interface")
    from evo.core import sync
    from evo.core.metrics import APE, PoseRelation

    from vtr_cli.commands.report import driven_path

    _, _, log_map, _ = replay
    out = tmp_path / f"t1.{fmt}"
    p = vtr("export", "path", "--map", log_map, "--trial", 1, "--format", fmt, "--out", out,
            "--json")
    assert p.returncode == 0, p.stderr
    res = strict_json(p.stdout)
    assert res["true_out"] == str(tmp_path / f"t1.true.{fmt}")
    read = {"tum": evo_io.read_tum_trajectory_file, "kitti": evo_io.read_kitti_poses_file,
            "csv": evo_io.read_euroc_csv_trajectory}[fmt]
    est, true = read(out), read(res["true_out"])
    vmap = load_map(log_map)
    steps = read_steps(vmap, 1)
    x, y = driven_path(vmap, steps)
    assert est.num_poses == res["poses"] == len(steps)  # every frame localized
    # driven_path is planar; the export composes each error with its vertex's full 3D pose
    # (R = Rz(yaw) Ry(pitch) Rx(roll)), whose x differs from the planar one by
    # lon cos(yaw) (cos p - 1) + lat (cos(yaw) sin p sin r + sin(yaw) (1 - cos r)): at most
    # |error| (1.5 tilt^2) for a tilt (rad) from level; 1e-7 m for the file's 9 digits
    tilt = np.array([np.arccos(np.clip(vmap.vertices.T_map_vertex(int(i))[2, 2], -1, 1))
                     for i in steps["vertex"]])
    err_m = np.hypot(steps["longitudinal_error_m"], steps["lateral_error_m"]).to_numpy()
    assert np.all(np.abs(est.positions_xyz[:, 0] - x) <= err_m * 1.5 * tilt ** 2 + 1e-7)
    np.testing.assert_allclose(true.positions_xyz[:, 1], steps["true_y_m"], atol=1e-6)
    if fmt != "kitti":
        np.testing.assert_allclose(est.timestamps, steps["stamp_ns"] / 1e9, atol=1e-6)
        est, true = sync.associate_trajectories(est, true)
    est.align(true)  # the map frame is VO's (the first teach pose), the truth's the world
    ape = APE(PoseRelation.translation_part)
    ape.process_data((true, est))
    # VO drifts 0.4 % over the 9 m test route (README) and relocalization adds millimetres
    assert ape.get_all_statistics()["rmse"] < 0.05


def test_untracked_teach_vertices_are_carried_into_the_repeat(replay, tmp_path):
    """Issue 17 item 2: steps at teach gaps are marked, and counted apart in the summary."""
    from vtr_cli.model.vertices import Vertices
    from vtr_cli.store.mapstore import write_map

    d, _, log_map, _ = replay
    vmap = load_map(log_map)
    v = vmap.vertices
    tracked = np.ones(len(v), dtype=bool)
    tracked[10:13] = False
    gapped = tmp_path / "gapped"
    write_map(gapped, vmap.info, Vertices(*(getattr(v, f) for f in (
        "stamp_ns", "distance_m", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")), tracked),
        keyframes=[vmap.keyframes[i] for i in range(len(v))])
    p = vtr("repeat", d / "trial1.mcap", "--map", gapped, "--trial", 1, "--json")
    assert p.returncode == 0, p.stderr
    res = strict_json(p.stdout)
    steps = read_steps(load_map(gapped), 1)
    at_gap = steps["vertex"].between(10, 12)
    assert (steps["vertex_tracked"] == (~at_gap).astype(int)).all()
    assert res["steps_at_untracked_vertices"] == int(at_gap.sum()) > 0
    assert res["max_lateral_error_tracked_m"] == pytest.approx(
        steps.loc[~at_gap, "lateral_error_m"].abs().max())


def test_an_odometry_topic_asked_for_must_be_in_the_log(replay, sim_teach, tmp_path):
    import shutil

    from tests.helpers.cli import one_line_error

    d = replay[0]
    m = shutil.copytree(sim_teach / "map", tmp_path / "m")
    one_line_error(vtr("repeat", d / "trial1.mcap", "--map", m, "--trial", 1, "--odometry",
                       "/absent"), 1, "no topic /absent", "/odom", "--odometry none")
    assert not (m / "trials" / "0001").exists()  # refused before any work


def test_export_hints_at_the_camera_frame(replay, tmp_path):
    _, _, log_map, _ = replay
    p = vtr("export", "path", "--map", log_map, "--format", "kitti", "--out", tmp_path / "p.txt")
    assert p.returncode == 0 and "--frame camera" in p.stderr
    p = vtr("export", "path", "--map", log_map, "--format", "kitti", "--frame", "camera",
            "--out", tmp_path / "c.txt")
    assert p.returncode == 0 and "--frame camera" not in p.stderr


def test_a_teach_log_of_map_json_that_is_no_path_gives_no_true_errors(tmp_path, monkeypatch,
                                                                     caplog):
    """Review 2: map.json's ``source.log`` is read as a path when the repeat log has ground
    truth; a crafted one that is no string (a number, a list) raised TypeError, a traceback
    after the whole repeat had run. It is said on stderr, and the trial goes without true
    errors, as when the teach log is not there."""
    from types import SimpleNamespace

    import pandas as pd

    import vtr_cli.logtruth as lt

    monkeypatch.setattr(lt, "_truth", lambda path: PoseSeries(np.zeros(1, np.int64), [np.eye(4)]))
    steps = pd.DataFrame({"stamp_ns": [0], "vertex": [0]})
    for bad in (5, ["teach.mcap"], {"path": "teach.mcap"}):
        vmap = SimpleNamespace(info=SimpleNamespace(source={"kind": "log", "log": bad}))
        with caplog.at_level("WARNING"):
            assert lt.add_log_truth(vmap, tmp_path / "r.mcap", steps) is steps
        assert "source.log" in caplog.text


def test_a_teach_log_recorded_again_at_its_path_gives_no_true_errors(tmp_path, monkeypatch,
                                                                      caplog):
    """Issue 29: re-recording the teach log at its old path silently changed every later
    trial's true errors (0.43 -> 2.36 m): nothing recorded which log the map was taught
    from. map.json's source.log_identity (size, stamps, truth digest) is checked first; a log
    of another size or ground truth gives no true errors, said on stderr."""
    from types import SimpleNamespace

    import pandas as pd

    import vtr_cli.logtruth as lt

    teach = tmp_path / "teach.mcap"
    teach.write_bytes(b"x" * 100)
    series = PoseSeries(np.array([0, 10], np.int64), [np.eye(4), np.eye(4)])
    monkeypatch.setattr(lt, "_truth", lambda path: series)
    ident = lt.log_identity(teach, 0, 10)
    assert ident["size_bytes"] == 100 and ident["truth_poses"] == 2
    steps = pd.DataFrame({"stamp_ns": [0], "vertex": [0]})
    vmap = SimpleNamespace(path=tmp_path, vertices=SimpleNamespace(stamp_ns=np.array([0])),
                           info=SimpleNamespace(source={"kind": "log", "log": str(teach),
                                                        "log_identity": ident}))
    assert "true_x_m" in lt.add_log_truth(vmap, tmp_path / "r.mcap", steps)  # the same log
    moved = np.eye(4)
    moved[0, 3] = 1.9
    monkeypatch.setattr(lt, "_truth", lambda path: PoseSeries(series.stamps_ns, [np.eye(4), moved]))
    with caplog.at_level("WARNING"):
        assert lt.add_log_truth(vmap, tmp_path / "r.mcap", steps) is steps
    assert "not the log the map was taught from (its ground truth differs" in caplog.text
    teach.write_bytes(b"x" * 101)
    caplog.clear()
    with caplog.at_level("WARNING"):
        assert lt.add_log_truth(vmap, tmp_path / "r.mcap", steps) is steps
    assert "101 bytes, the map was taught from 100" in caplog.text
