"""A log repeat that never localized, or stopped short of the route's end: not completed,
learns nothing, and leaves a map every command still reads (issue 26, defect 1)."""

import json
import shutil

import numpy as np
import pytest

from tests.helpers.cli import vtr
from tests.helpers.logs import crafted_stereo_log
from tests.helpers.paths import SAMPLE, shared
from vtr_cli.errors import TrialError
from vtr_cli.model.memory import Memory
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import read_memory, read_summary, write_trial


def _map_stays_usable(m, tmp_path, log) -> None:
    """Every command that reads trial 1 reads it; trial 2 runs after it."""
    for args in (("report", "--map", m, "--out", tmp_path / "report"),
                 ("ilc", "check", "--map", m, "--trial", 1),
                 ("export", "trial", "--map", m, "--trial", 1, "--out", tmp_path / "t1.mcap",
                  "--no-images")):
        p = vtr(*args)
        assert p.returncode in (0, 3) and "damaged" not in p.stderr, (args, p.stderr)
        assert "Traceback" not in p.stderr, p.stderr
    p = vtr("repeat", log, "--map", m, "--trial", 2, "--json", "--experiences", 0)
    assert p.returncode in (0, 3) and "Traceback" not in p.stderr, p.stderr


def _unlearned(m) -> None:
    """Trial 1 was not completed and learned nothing: its memory is the empty one."""
    vmap = load_map(m)
    s = read_summary(vmap, 1)
    assert s["completed"] is False and s["degraded"] is True
    assert np.all(read_memory(vmap, 1).omega_ff_radps == 0.0)


def test_a_log_that_never_localizes_is_not_completed(sample_teach, tmp_path):
    """Blank frames (a uniform grey, another each frame: no features, no frozen camera)
    against the sample map: every frame lost."""
    m = shutil.copytree(sample_teach[0], tmp_path / "m")
    blank = crafted_stereo_log(
        SAMPLE / "exp1-repeat.mcap", tmp_path / "blank.mcap",
        lambda frames: [(s, np.full_like(a, 20 + k % 200), np.full_like(b, 20 + k % 200))
                        for k, (s, a, b) in enumerate(frames[:40])])
    p = vtr("repeat", blank, "--map", m, "--trial", 1, "--json", "--experiences", 0)
    assert p.returncode == 3, p.stderr
    out = json.loads(p.stdout)
    assert out["localized_fraction"] == 0.0 and not out["completed"]
    _unlearned(m)
    assert np.isnan(read_summary(load_map(m), 1)["speed_mps"])  # no speed measured: null
    _map_stays_usable(m, tmp_path, blank)


def test_a_log_that_stops_short_of_the_end_is_not_completed(sample_teach, tmp_path):
    """The sample repeat log's first half: it localizes, but ends mid-route."""
    m = shutil.copytree(sample_teach[0], tmp_path / "m")
    half = crafted_stereo_log(SAMPLE / "exp1-repeat.mcap", tmp_path / "half.mcap",
                              lambda frames: frames[:len(frames) // 2])
    p = vtr("repeat", half, "--map", m, "--trial", 1, "--json", "--experiences", 0)
    assert p.returncode == 3, p.stderr
    out = json.loads(p.stdout)
    assert out["localized_fraction"] > 0.9 and not out["completed"]
    _unlearned(m)
    assert any("route not finished" in c for c in out["degraded_causes"])


def test_the_whole_sample_log_completes_and_learns(sample_teach, tmp_path):
    """The other side of the rule: the full sample repeat log reaches the end and learns."""
    m = shutil.copytree(sample_teach[0], tmp_path / "m")
    p = vtr("repeat", SAMPLE / "exp1-repeat.mcap", "--map", m, "--trial", 1, "--json",
            "--experiences", 0)
    assert p.returncode in (0, 3), p.stderr
    assert json.loads(p.stdout)["completed"]
    assert np.abs(read_memory(load_map(m), 1).omega_ff_radps).max() > 0


def test_another_road_never_localizes_and_the_map_stays_usable(kitti_even_map, tmp_path):
    """The issue's case: kitti-05-turn's odd frames against the map of kitti-straight's even
    frames (same camera, another road)."""
    from vtr_cli.commands.convert import ConvertConfig, convert

    log = tmp_path / "turn-odd.mcap"
    convert(ConvertConfig("kitti", shared("kitti-05-turn"), log, first=1, every=2))
    m = shutil.copytree(kitti_even_map, tmp_path / "m")
    p = vtr("repeat", log, "--map", m, "--trial", 1, "--json", "--experiences", 0)
    assert p.returncode == 3, p.stderr
    out = json.loads(p.stdout)
    assert out["localized_fraction"] == 0.0 and not out["completed"]
    _unlearned(m)
    _map_stays_usable(m, tmp_path, log)


def test_the_writer_refuses_what_the_reader_would(small_map):
    """A summary the reader refuses (a figure of the wrong type) is never put in place."""
    import pandas as pd

    vmap = load_map(small_map)
    steps = pd.DataFrame({c: [0.0] for c in (
        "step", "time_s", "vertex", "distance_m", "longitudinal_error_m", "lateral_error_m",
        "heading_error_rad", "speed_mps", "omega_fb_radps", "omega_ff_radps",
        "omega_cmd_radps")}).astype({"step": int, "vertex": int}).assign(status="localized")
    with pytest.raises(TrialError, match="readers would refuse"):
        write_trial(vmap, 1, {"speed_mps": "fast"}, steps,
                    Memory.empty(vmap.info.map_id, len(vmap.vertices)))
    assert not (vmap.trials_dir / "0001").exists()


def test_the_odd_frames_of_the_taught_road_complete_and_learn(kitti_even_map, tmp_path):
    """The other side on real data: kitti-straight's odd frames against its even frames' map
    end 1.2 m (a frame) before the last vertex, in the route's last vertex gap: completed."""
    from vtr_cli.commands.convert import ConvertConfig, convert

    log = tmp_path / "odd.mcap"
    convert(ConvertConfig("kitti", shared("kitti-straight"), log, first=1, every=2))
    m = shutil.copytree(kitti_even_map, tmp_path / "m")
    p = vtr("repeat", log, "--map", m, "--trial", 1, "--json", "--experiences", 0)
    assert p.returncode in (0, 3), p.stderr
    assert json.loads(p.stdout)["completed"]
    assert np.abs(read_memory(load_map(m), 1).omega_ff_radps).max() > 0
