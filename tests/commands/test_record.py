"""vtr sim record, vtr info and vtr convert end to end through the command."""

import json

import numpy as np
import pytest

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.paths import shared
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import StereoStream, detect_stereo, resolve_calibration


@pytest.fixture
def scen(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SMALL_SCENARIO.replace("[localization]", "[camera]\nrate_hz = 2\n[localization]"))
    return p


def test_record_teach_and_repeat_logs(tmp_path, scen):
    p = vtr("sim", "record", scen, "--out", tmp_path / "teach.mcap", "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["pass"] == "teach" and res["frames"] >= 40
    log = Log(tmp_path / "teach.mcap")
    counts = {t.name: t.count for t in log.topics()}
    for topic in ("/stereo/left/image_raw", "/stereo/right/image_raw", "/stereo/left/camera_info",
                  "/ground_truth/pose", "/odom", "/cmd_vel", "/tf_static"):
        assert counts.get(topic, 0) > 0, topic
    assert counts["/stereo/left/image_raw"] == res["frames"]
    topics = detect_stereo(log)
    cal = resolve_calibration(log, topics)
    assert cal.baseline_m == pytest.approx(0.24) and cal.fx_px == 400.0
    frames = list(StereoStream(log, topics, cal))
    assert len(frames) == res["frames"]
    # wheel odometry drifts, but stays near the truth over a few metres
    truth = [m.msg.pose.position for m in log.messages(["/ground_truth/pose"])]
    odom = [m.msg.pose.pose.position for m in log.messages(["/odom"])]
    err = np.hypot(truth[-1].x - odom[-1].x, truth[-1].y - odom[-1].y)
    assert 0.0 < err < 0.05 * res["distance_m"]
    tf = next(iter(log.messages(["/tf_static"]))).msg.transforms
    assert {t.child_frame_id for t in tf} == {"stereo_left_optical", "stereo_right_optical"}

    p = vtr("sim", "record", scen, "--pass", "repeat", "--trial", 2, "--compressed", "jpeg",
            "--out", tmp_path / "bag/", "--json")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
    p = vtr("info", tmp_path / "bag", "--json")
    assert p.returncode == 0, p.stderr
    info = json.loads(p.stdout)
    assert info["stereo"]["left"] == "/stereo/left/image_raw/compressed"
    assert info["stereo"]["encoding"] == "jpeg"
    one_line_error(vtr("sim", "record", scen, "--out", tmp_path / "teach.mcap"), 1, "exists",
                   "--force")


def test_info_errors_exit_1(tmp_path):
    (tmp_path / "x.mcap").write_text("nope")
    one_line_error(vtr("info", tmp_path / "x.mcap"), 1, "not an MCAP file")
    one_line_error(vtr("info", shared("t265-ros2")), 1, "no CameraInfo", "--calib")
    p = vtr("info", shared("t265-ros2"), "--calib", shared("kitti-straight") / "calib.txt",
            "--baseline", "0.064", "--json")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["stereo"]["baseline_m"] == 0.064


def test_convert_through_the_command(tmp_path):
    p = vtr("convert", "kitti", shared("kitti-straight"), "--out", tmp_path / "k.mcap",
            "--compressed", "png", "--json")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["pairs"] == 51
    p = vtr("info", tmp_path / "k.mcap", "--json")
    assert json.loads(p.stdout)["stereo"]["width"] == 1226


def test_teach_from_the_sample_log_through_the_command(sample_teach, tmp_path):
    m, p = sample_teach  # vtr teach exp1-teach.mcap --map M --json (shared)
    assert p.returncode in (0, 3), p.stderr  # 3: some frames could not be tracked
    res = json.loads(p.stdout)
    assert res["frames"] == 137 and res["vertices"] > 100
    assert 35.0 < res["distance_m"] < 45.0
    assert (m / "keyframes").is_dir()
    p = vtr("export", "path", "--map", m, "--format", "tum", "--out", tmp_path / "p.tum")
    assert p.returncode == 0, p.stderr
    assert vtr("teach", "--map", tmp_path / "x").returncode == 2  # neither LOG nor --sim


def test_recorded_logs_say_what_made_them(tmp_path, scen):
    from vtr_cli.commands.record import RecordConfig, record
    from vtr_cli.commands.teach import TeachConfig, teach
    from vtr_cli.sim.scenario import load_scenario
    from vtr_cli.store.mapstore import load_map

    record(RecordConfig(scen, tmp_path / "t.mcap"))
    meta = Log(tmp_path / "t.mcap").metadata()["vtr_sim"]
    assert meta["scenario_sha256"] == load_scenario(scen).sha256 and meta["pass"] == "teach"
    teach(TeachConfig(map_dir=tmp_path / "m", log=tmp_path / "t.mcap"))
    assert load_map(tmp_path / "m").info.source["recorded_by"]["scenario"] == "small"


def test_record_reports_progress_per_frame(tmp_path, scen):
    """Issue 17 item 6: a recording (seconds to minutes) says how far it got: once per frame,
    against the frames the route takes at the pass's speed, and 100 % when it is written."""
    from vtr_cli.commands.record import RecordConfig, record

    calls = []
    res = record(RecordConfig(scen, tmp_path / "t.mcap",
                              progress=lambda done, total: calls.append((done, total))))
    assert len(calls) == res.frames + 1 and len({total for _, total in calls}) == 1
    done = [d for d, _ in calls]
    assert done == sorted(done) and calls[-1][0] == calls[-1][1]


def test_a_raw_recording_says_how_large_it_will_be_before_it_starts(tmp_path, caplog):
    """``vtr sim record`` without --compressed wrote hundreds of MB of raw images without a
    word; it now says, before it starts, about how many bytes of images it will write, and the
    log it writes is about that large (the images are nearly all of it: the other messages of a
    frame are hundreds of bytes against a 2 x 640 x 480 pair; the route's start and stop make
    the pass longer than its length over its speed, hence the margin)."""
    import logging
    import re

    from vtr_cli.commands.record import RecordConfig, record

    (tmp_path / "s.toml").write_text(SMALL_SCENARIO)
    with caplog.at_level(logging.INFO, logger="vtr_cli"):
        record(RecordConfig(tmp_path / "s.toml", tmp_path / "raw.mcap", rate_hz=2.0))
    notes = [r.getMessage() for r in caplog.records if "raw stereo pairs" in r.getMessage()]
    assert len(notes) == 1, caplog.text
    amount, unit = re.search(r"about ([\d.]+) (GB|MB) of images", notes[0]).groups()
    said = float(amount) * (1e9 if unit == "GB" else 1e6)
    actual = (tmp_path / "raw.mcap").stat().st_size
    assert 0.7 * actual <= said <= 1.3 * actual, (said, actual)
