"""vtr repeat on recorded logs: a --record'ed simulator trial replayed, glare (lost frames)."""

import json
import shutil

import numpy as np
import pytest

from tests.helpers.cli import vtr
from tests.helpers.golden import assert_golden
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.commands.record import RecordConfig, record
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.control.ilc import passed_while_lost
from vtr_cli.sim.robot import STAMP_ORIGIN_NS
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import STEPS_FILE, read_memory, read_steps, trial_dir

# the camera is blinded for 0.6 m, 4.0-4.6 m along the route, in repeat passes only
GLARE = SMALL_SCENARIO + """
[[zones]]
kind = "glare"
from_m = 4.0
to_m = 4.6
"""


def _copy_map(src, dst):
    shutil.copytree(src, dst)
    return dst


@pytest.fixture(scope="module")
def recorded_trial(sim_vision_trial):
    """Trial 1 of the small scenario with vision in the loop, recorded with --record (the
    shared ``sim_vision_trial``: read only)."""
    d, m, r = sim_vision_trial
    assert r.completed and not r.degraded
    return d, m


def test_replayed_trial_reproduces_the_simulators_errors(recorded_trial, sim_teach, tmp_path):
    d, sim_map = recorded_trial
    replay_map = _copy_map(sim_teach / "map", tmp_path / "replay-map")
    p = vtr("repeat", d / "trial1.mcap", "--map", replay_map, "--trial", 1, "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["localized_fraction"] == 1.0 and out["frames_lost"] == 0
    assert out["localization"] == "vision"

    sim = read_steps(load_map(sim_map), 1)
    rep = read_steps(load_map(replay_map), 1)
    sim["stamp_ns"] = STAMP_ORIGIN_NS + np.round(sim["time_s"] * 1e9).astype(np.int64)
    both = sim.merge(rep, on="stamp_ns", suffixes=("_sim", "_log"))
    assert len(both) >= 0.95 * len(rep)  # camera and control both at 10 Hz
    # the log's frames are JPEG (q90) of what the loop saw: the same estimate within the noise
    d_lat = np.abs(both["lateral_error_m_sim"] - both["lateral_error_m_log"])
    d_head = np.degrees(np.abs(both["heading_error_rad_sim"] - both["heading_error_rad_log"]))
    assert np.median(d_lat) < 0.005 and np.percentile(d_lat, 99) < 0.03
    assert np.median(d_head) < 0.1 and np.percentile(d_head, 99) < 0.5
    # and against the simulator's truth, as accurate as the loop itself
    d_true = np.abs(both["true_lateral_error_m_sim"] - both["lateral_error_m_log"])
    assert np.median(d_true) < 0.02 and np.percentile(d_true, 99) < 0.05
    # /cmd_vel (what the simulated robot was told) sits beside the command computed from the
    # log; they differ through the wheel odometry's speed (1.5 % scale error) and JPEG only
    d_cmd = np.abs(both["logged_omega_cmd_radps"] - both["omega_cmd_radps_log"])
    assert np.median(d_cmd) < np.radians(0.5)
    # the memory learned from the replay is the one learned in the simulator
    ff_sim = read_memory(load_map(sim_map), 1).omega_ff_radps
    ff_log = read_memory(load_map(replay_map), 1).omega_ff_radps
    assert np.abs(ff_sim).max() > np.radians(1.0)
    assert np.abs(ff_sim - ff_log).max() < 0.2 * np.abs(ff_sim).max()


def test_scenario_as_params_gives_the_simulators_convergence_check(recorded_trial, sim_teach,
                                                                  replay, tmp_path):
    """A scenario file as --params: its [robot] is the plant the check models; the check of the
    replayed trial then reads what the simulator's did. Without it the plant is the paper's
    (no delay or lag) at the log's command rate (/cmd_vel), not the frame rate."""
    from vtr_cli.store.trials import read_summary

    d, sim_map = recorded_trial
    sim = read_summary(load_map(sim_map), 1)
    m = _copy_map(sim_teach / "map", tmp_path / "map")
    p = vtr("repeat", d / "trial1.mcap", "--map", m, "--trial", 1, "--params",
            sim_teach / "s.toml")
    assert p.returncode == 0, p.stderr
    got = read_summary(load_map(m), 1)
    assert got["plant_model"] == pytest.approx(sim["plant_model"], rel=0.01)
    assert got["convergence_spectral_radius"] == pytest.approx(
        sim["convergence_spectral_radius"], abs=0.02)
    # without --params, a log recorded by vtr carries its robot (vtr_sim metadata): the same
    # plant and check (issue 14 defect 8); the shared replay's trial 1 ran so
    _, _, log_map, runs = replay
    assert runs[0].returncode == 0, runs[0].stderr
    got = read_summary(load_map(log_map), 1)
    assert got["plant_model"] == pytest.approx(sim["plant_model"], rel=0.01)
    assert got["plant_source"].endswith("(vtr_sim robot)")


def test_log_trial_numbering_and_report(replay, sim_teach, tmp_path):
    """Trials on a log are numbered as in the simulator: 2 before 1 is refused; the shared
    replay ran trial 1, then 2, through the command; the report reads them; --speed is
    refused."""
    d, _, log_map, runs = replay
    m = _copy_map(sim_teach / "map", tmp_path / "map")
    assert vtr("repeat", d / "trial1.mcap", "--map", m, "--trial", 2).returncode == 1
    assert [r.returncode for r in runs] == [0, 0], [r.stderr for r in runs]  # trials 1, 2
    p = vtr("report", "--map", log_map, "--out", tmp_path / "report")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "report" / "summary.csv").is_file()
    m = _copy_map(log_map, tmp_path / "log-map")
    p = vtr("repeat", d / "trial1.mcap", "--map", m, "--trial", 3, "--speed", 1.0)
    assert p.returncode == 2  # --speed is for the simulator


@pytest.fixture(scope="module")
def glare(tmp_path_factory):
    """The small scenario with a glare zone: recorded teach log and its VO-taught map."""
    d = tmp_path_factory.mktemp("glare")
    (d / "s.toml").write_text(GLARE)
    record(RecordConfig(d / "s.toml", d / "teach.mcap"))
    teach(TeachConfig(map_dir=d / "map", log=d / "teach.mcap"))
    return d


def test_short_glare_is_dead_reckoned_in_the_simulator(glare, tmp_path):
    m = _copy_map(glare / "map", tmp_path / "map")
    r = repeat(RepeatConfig(map_dir=m, scenario_path=glare / "s.toml", trial=1,
                            record=tmp_path / "glare.mcap"))
    steps = read_steps(load_map(m), 1)
    assert r.completed and r.interventions == 0 and not r.degraded
    assert "dead-reckoned" in set(steps["status"]) and "lost" not in set(steps["status"])
    assert 0.9 < r.localized_fraction < 1.0

    # replayed, the glare frames have no features for VO either: the wheel odometry bridges
    # them; without it they are lost, then found again
    m1 = _copy_map(glare / "map", tmp_path / "replay-odom")
    p = vtr("repeat", tmp_path / "glare.mcap", "--map", m1, "--trial", 1, "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["frames_lost"] == 0 and out["localized_fraction"] < 1.0  # dead-reckoned
    m2 = _copy_map(glare / "map", tmp_path / "replay")
    p = vtr("repeat", tmp_path / "glare.mcap", "--map", m2, "--trial", 1, "--json",
            "--odometry", "none")
    assert p.returncode == 3, p.stderr  # finished degraded
    out = json.loads(p.stdout)
    assert out["frames_lost"] > 0 and out["degraded"]
    rep = read_steps(load_map(m2), 1)
    lost = passed_while_lost(rep["vertex"], rep["ilc_lateral_error_m"], len(load_map(m2).vertices))
    assert lost.sum() >= 2  # 0.6 m of glare: vertices passed unseen
    assert rep["status"].iloc[-1] == "localized"  # relocalized after the glare
    ff = read_memory(load_map(m2), 1).omega_ff_radps
    assert np.all(ff[lost] == 0.0) and np.abs(ff[~lost]).max() > 0  # lost vertices keep theirs


def test_lost_longer_than_the_limit_stops_the_robot(glare, tmp_path):
    """At 0.2 m/s the 0.6 m of glare last 3 s, longer than the 2 s of dead reckoning allowed."""
    m = _copy_map(glare / "map", tmp_path / "map")
    p = vtr("repeat", "--sim", glare / "s.toml", "--map", m, "--trial", 1, "--speed", 0.2,
            "--json")
    assert p.returncode == 3, p.stderr
    out = json.loads(p.stdout)
    assert out["interventions"] == 1 and not out["completed"] and out["degraded"]
    steps = read_steps(load_map(m), 1)
    assert steps["status"].iloc[-1] == "lost"
    assert steps["distance_m"].iloc[-1] < 4.6  # stopped in the glare, 1 m of it at most
    mem = read_memory(load_map(m), 1)
    reached = int(steps["vertex"].max())
    assert np.all(mem.omega_ff_radps[reached + 1:] == 0.0)  # never reached: nothing learned


def test_kitti_even_frames_taught_odd_frames_repeated(kitti_even_map, tmp_path):
    """The odd frames of the KITTI drive repeat the route taught from its even frames (the
    shared map, copied); the errors vtr reports agree with those from poses.txt (the truth to
    the vertex vtr chose)."""
    import math

    from tests.helpers.paths import shared
    from vtr_cli.commands.convert import ConvertConfig, convert
    from vtr_cli.datasets.common import R_BASE_OPTICAL
    from vtr_cli.datasets.kitti import STAMP_ORIGIN_NS

    src = shared("kitti-straight")
    convert(ConvertConfig("kitti", src, tmp_path / "odd.mcap", first=1, every=2))
    shutil.copytree(kitti_even_map, tmp_path / "m")
    r = repeat(RepeatConfig(map_dir=tmp_path / "m", trial=1, log=tmp_path / "odd.mcap"))
    assert r.localized_fraction == 1.0 and r.frames_lost == 0
    vmap = load_map(tmp_path / "m")
    # frozen before the one step loop (issue 26): third-party data, so its SHA-256 only
    assert_golden("kitti-even-odd.csv", trial_dir(vmap, 1) / STEPS_FILE, whole=False)
    steps = read_steps(vmap, 1)
    assert len(steps) == 25

    C = np.eye(4)
    C[:3, :3] = R_BASE_OPTICAL
    poses = np.loadtxt(src / "poses.txt").reshape(-1, 3, 4)

    def base(stamp_ns):  # base_link (at the left camera, REP 103) in the first frame's
        T = np.vstack([poses[round((int(stamp_ns) - STAMP_ORIGIN_NS) / 1e8)], [0, 0, 0, 1]])
        return C @ T @ C.T

    d_lat, d_head = [], []
    for row in steps.itertuples():
        T = np.linalg.inv(base(vmap.vertices.stamp_ns[row.vertex])) @ base(row.stamp_ns)
        d_lat.append(row.lateral_error_m - T[1, 3])
        d_head.append(math.degrees(row.heading_error_rad - math.atan2(T[1, 0], T[0, 0])))
    # measured: 1.1 cm and 0.03 deg median (frames are 1.2 m from their nearest vertex)
    assert np.median(np.abs(d_lat)) < 0.05
    assert np.median(np.abs(d_head)) < 0.5


@pytest.fixture(scope="module")
def sample_map(sample_teach):
    """The map taught from the sample teach log (shared, read only: tests repeat on copies)."""
    m, p = sample_teach
    assert p.returncode in (0, 3), p.stderr  # 3: some frames could not be tracked
    return m


def test_a_log_that_starts_mid_route_is_found(sample_map, tmp_path):
    """The sample repeat log from its 60th frame on (about 20 m in, far outside the first
    search window): the search sweeps out until a frame relocalizes, then tracks."""
    from tests.helpers.paths import SAMPLE
    from vtr_cli.logs.reader import Log
    from vtr_cli.logs.stereo import StereoOptions, StereoStream, choose_stereo
    from vtr_cli.logs.writer import LogWriter, camera_info_fields

    log = Log(SAMPLE / "exp1-repeat.mcap")
    topics, cal = choose_stereo(log, StereoOptions())
    info_l = camera_info_fields(cal.width, cal.height, cal.fx_px, cal.fy_px, cal.cx_px, cal.cy_px)
    info_r = camera_info_fields(cal.width, cal.height, cal.fx_px, cal.fy_px, cal.cx_px, cal.cy_px,
                                -cal.fx_px * cal.baseline_m)
    with LogWriter(tmp_path / "late.mcap") as out:
        for k, frame in enumerate(StereoStream(log, topics, cal)):
            if k < 60:
                continue
            for side, img, info in (("left", frame.left, info_l), ("right", frame.right, info_r)):
                out.camera_info(f"/stereo/{side}/camera_info", frame.stamp_ns, side, info)
                out.image(f"/stereo/{side}/image_raw", frame.stamp_ns, side, img, "jpeg")
    _copy_map(sample_map, tmp_path / "m")
    r = repeat(RepeatConfig(map_dir=tmp_path / "m", trial=1, log=tmp_path / "late.mcap"))
    steps = read_steps(load_map(tmp_path / "m"), 1)
    assert len(steps) == 57 and r.frames_lost <= 3  # found within a few frames
    first = steps[steps["status"] == "localized"].iloc[0]
    assert first["distance_m"] > 15.0  # where the log really starts, not the route's start
    assert steps["status"].iloc[-1] == "localized"


def test_the_check_models_the_robots_control_rate_not_the_cameras(sample_map, tmp_path):
    """The sample repeat log has frames at 1 Hz and /cmd_vel at 10 Hz: the robot was
    controlled at 10 Hz, and that is the rate the convergence check steps its model at."""
    from tests.helpers.paths import SAMPLE
    from vtr_cli.sim.scenario import load_scenario
    from vtr_cli.store.trials import read_summary

    _copy_map(sample_map, tmp_path / "m")
    r = repeat(RepeatConfig(map_dir=tmp_path / "m", trial=1, log=SAMPLE / "exp1-repeat.mcap"))
    assert r.frames_lost == 0
    # the sample log's step table, frozen before the one step loop (issue 26)
    assert_golden("sample-exp1-repeat.csv", trial_dir(load_map(tmp_path / "m"), 1) / STEPS_FILE)
    summary = read_summary(load_map(tmp_path / "m"), 1)
    plant = summary["plant_model"]
    assert plant["control_rate_hz"] == pytest.approx(10.0, rel=0.02)
    # the README's walk-through (issue 14 defect 8): the log was recorded before logs carried
    # their robot; the scenario beside it with the recorded SHA-256 gives the plant
    robot = load_scenario(SAMPLE / "exp1-side-slope.toml").robot
    assert (plant["delay_s"], plant["lag_s"]) == (robot.delay_s, robot.lag_s)
    assert summary["plant_source"] == str(SAMPLE / "exp1-side-slope.toml")
