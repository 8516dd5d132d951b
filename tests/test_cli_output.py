"""The command line's own output: help texts that hold what the code accepts, -v's debug lines,
--json on a failure, the results of ilc tune as a person reads them."""

import json
import os
import subprocess
import sys

import click
from click.testing import CliRunner

from tests.helpers.cli import vtr
from tests.helpers.paths import SAMPLE
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.cli import main


def commands(group: click.Group = main, name: str = "vtr"):
    """(name, command) of every vtr command, groups included."""
    yield name, group
    for sub_name, sub in getattr(group, "commands", {}).items():
        yield from commands(sub, f"{name} {sub_name}")


def test_every_option_has_a_help_text_and_no_unbounded_range_shows():
    """--jpeg-quality had no help, and an unbounded number option (--baseline, --extrinsic)
    showed click's ``[x<=None]``."""
    for name, cmd in commands():
        for p in cmd.params:
            if isinstance(p, click.Option) and p.name not in ("help", "version"):
                assert p.help, f"{name} {p.opts[-1]} has no help text"
        ctx = click.Context(cmd, info_name=name)
        assert "None]" not in cmd.get_help(ctx), f"{name} --help shows a range of None"


def test_params_help_names_every_plant_key_the_code_reads():
    """--params's help listed the [plant] keys but not max_yaw_rate_dps, which it reads."""
    from vtr_cli.cli import repeat
    from vtr_cli.sim.scenario import parse_scenario, plant_of

    params = next(p for p in repeat.params if p.name == "params_path")
    text = " ".join(params.help.split())
    for key in plant_of(parse_scenario(SMALL_SCENARIO).robot):
        assert key in text, f"--params help does not name [plant] {key}"


def test_strict_is_on_every_command_that_reads_a_log():
    """Commands that read logs take --strict; convert log lacked it."""
    log_readers = {"vtr info", "vtr teach", "vtr repeat", "vtr convert log"}
    for name, cmd in commands():
        if name in log_readers:
            assert any(p.name == "strict" for p in cmd.params), f"{name} has no --strict"


def test_verbose_gives_debug_lines(tmp_path):
    """-v promised debug lines and changed nothing: now each command says, at debug level, what
    it ran with and how long it took; without -v there are none."""
    plain = vtr("info", SAMPLE / "exp1-teach.mcap")
    verbose = vtr("info", SAMPLE / "exp1-teach.mcap", "-v")
    assert plain.returncode == verbose.returncode == 0, verbose.stderr
    assert "DEBUG" not in plain.stderr
    debug = [ln for ln in verbose.stderr.splitlines() if ln.startswith("vtr: DEBUG: ")]
    assert any("exp1-teach.mcap" in ln for ln in debug) and any(" s" in ln for ln in debug)


def test_a_failure_under_json_is_a_json_object_on_stdout(tmp_path):
    """``teach --json`` printed nothing on stdout when it failed: a pipeline learnt nothing.
    Now stdout holds the error and the exit code, stderr the usual one line."""
    bad = tmp_path / "not-a-log.mcap"
    bad.write_bytes(b"this is no log")
    p = vtr("teach", bad, "--map", tmp_path / "m", "--json")
    assert p.returncode == 1
    out = json.loads(p.stdout)
    assert out["exit_code"] == 1 and "not-a-log.mcap" in out["error"]
    assert f"vtr: error: {out['error']}" in p.stderr


def test_a_usage_error_under_json_is_a_json_object_on_stdout(tmp_path):
    """A usage error (exit 2: an unknown option, a value out of range, an unknown command)
    printed nothing on stdout under --json, where every other failure prints its error and
    exit code; stderr keeps click's usage lines."""
    cases = [("info", SAMPLE / "exp1-teach.mcap", "--json", "--bogus"),
             ("repeat", "--json", "--map", tmp_path / "m", "--trial", 0),
             ("frobnicate", "--json")]
    for args in cases:
        p = vtr(*args)
        assert p.returncode == 2, (args, p.stderr)
        out = json.loads(p.stdout)
        assert out["exit_code"] == 2 and out["error"], (args, out)
        assert f"Error: {out['error']}" in p.stderr, (args, p.stderr)
    plain = vtr("repeat", "--map", tmp_path / "m", "--trial", 0)  # no --json: stdout stays empty
    assert plain.returncode == 2 and plain.stdout == ""


def test_ilc_tune_prints_its_best_settings_as_words(monkeypatch, tmp_path):
    """ilc tune printed its best settings as a Python dict ({'gamma_l': 1.0, ...})."""
    from vtr_cli.commands import ilc_tune as tune

    class Result:
        rows = [{"gamma_l": 1.0, "lateral_reduction": 2.5}]
        best = {"gamma_l": 1.0, "gamma_h": 0.5, "lookahead": 3}
        written = None

    monkeypatch.setattr(tune, "tune", lambda cfg: Result())
    (tmp_path / "s.toml").write_text(SMALL_SCENARIO)
    r = CliRunner().invoke(main, ["ilc", "tune", "--sim", str(tmp_path / "s.toml")])
    assert r.exit_code == 0, r.output
    best = [ln for ln in r.output.splitlines() if ln.startswith("best: ")]
    assert best == ["best: gamma_l 1, gamma_h 0.5, lookahead 3"], r.output


_IMPORTED = """
import sys
from vtr_cli.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print("imported:", *sorted(m for m in ("cv2", "numba", "scipy", "rosbags", "mcap", "matplotlib")
                           if m in sys.modules))
"""


def test_commands_on_a_map_import_no_log_reader_and_no_opencv(sample_teach, tmp_path):
    """Every command paid 2-4 s starting: reading a map checked its disparity offset against
    the VO's bound, which imported OpenCV, numba and scipy with the VO, and ``info --map``
    imported the log readers (rosbags, mcap) and OpenCV for a map. What a command imports
    is what it uses: matplotlib for report alone, no log reader and no OpenCV for a map."""
    m = sample_teach[0]
    for args, allowed in ((["info", "--map", m], set()),
                          (["report", "--map", m, "--out", tmp_path / "r"], {"matplotlib"}),
                          (["--help"], set())):
        p = subprocess.run([sys.executable, "-c", _IMPORTED, *map(str, args)],
                           capture_output=True, text=True, env=os.environ | {"MPLBACKEND": "Agg"})
        last = p.stdout.strip().splitlines()[-1].split()
        assert last[0] == "imported:", (args, p.stdout[-300:], p.stderr[-300:])
        imported = set(last[1:])
        assert imported <= allowed, (args, imported, p.stderr[-500:])
