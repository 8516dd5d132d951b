"""Short logs and maps: a 1-frame log against a 2-vertex map is a result, never a traceback
(issue 26, defect 2)."""

import json

import pytest

from tests.helpers.cli import vtr
from tests.helpers.logs import crafted_stereo_log
from tests.helpers.paths import SAMPLE, shared


def _short_map_and_log(tmp_path, teach_log, repeat_log, teach_frames, repeat_frame):
    t = crafted_stereo_log(teach_log, tmp_path / "teach2.mcap",
                           lambda f: [f[i] for i in teach_frames])
    r = crafted_stereo_log(repeat_log, tmp_path / "repeat1.mcap", lambda f: [f[repeat_frame]])
    p = vtr("teach", t, "--map", tmp_path / "m", "--json")
    assert p.returncode in (0, 3), p.stderr
    assert json.loads(p.stdout)["vertices"] == 2
    return tmp_path / "m", r


def _every_command_answers(m, log, tmp_path):
    p = vtr("repeat", log, "--map", m, "--trial", 1, "--json")
    assert p.returncode in (0, 3) and "Traceback" not in p.stderr, p.stderr
    out = json.loads(p.stdout)
    assert out["steps"] == 1
    for args in (("ilc", "check", "--map", m, "--json"),
                 ("report", "--map", m, "--out", tmp_path / "rep"),
                 ("export", "path", "--map", m, "--trial", 1, "--format", "tum",
                  "--out", tmp_path / "p.tum")):
        p = vtr(*args)
        # the contract for short logs and maps: a result, or one line saying why (an
        # export of a trial that never localized has nothing to export)
        assert "Traceback" not in p.stderr, (args, p.stderr)
        assert p.returncode in (0, 3) or (p.returncode == 1 and len(
            p.stderr.strip().splitlines()) == 1), (args, p.returncode, p.stderr)


def test_one_frame_against_two_vertices_of_the_sample(tmp_path):
    """Two consecutive sample teach frames (0.27 m apart: two vertices), one repeat frame
    beside them (the repeat runs about 0.5 m to the side there: whether that one frame
    relocalizes is the front end's call, and both outcomes must leave every command working)."""
    m, log = _short_map_and_log(tmp_path, SAMPLE / "exp1-teach.mcap",
                                SAMPLE / "exp1-repeat.mcap", (40, 41), 38)
    _every_command_answers(m, log, tmp_path)


@pytest.mark.parametrize("seq", ["kitti-straight"])
def test_one_frame_against_two_vertices_of_kitti(seq, tmp_path):
    """The issue's case: a map from two KITTI frames, a log of one frame between them."""
    from vtr_cli.commands.convert import ConvertConfig, convert

    src = tmp_path / "all.mcap"
    convert(ConvertConfig("kitti", shared(seq), src))
    m, log = _short_map_and_log(tmp_path, src, src, (0, 2), 1)
    _every_command_answers(m, log, tmp_path)
