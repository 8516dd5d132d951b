"""End-to-end: the real ``vtr`` command in subprocesses, its exit codes, output and files."""

import json
import os
import subprocess
import sys

import pytest

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.paths import EXP1
from tests.helpers.scenarios import SMALL_SCENARIO
from vtr_cli.store.mapstore import MAP_VERSION

REQUIRED = ("trial", "speed_mps", "max_lateral_error_m", "rms_lateral_error_m",
            "max_heading_error_deg", "rms_heading_error_deg", "interventions")


@pytest.fixture
def scen(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SMALL_SCENARIO)
    return p


def test_teach_repeat_report_through_the_command(tmp_path, scen):
    """One map through teach, repeat and report: the files, --json (strict JSON) and the plain
    human output; -v after the subcommand (one run of each command checked for all three)."""
    m = tmp_path / "map"
    p = vtr("teach", "--sim", scen, "--map", m, "--json", "-v")
    assert p.returncode == 0, p.stderr
    res = strict_json(p.stdout)
    assert res["vertices"] > 30 and res["frames_per_s"] is None  # no frames in the simulator
    assert (m / "map.json").is_file() and (m / "vertices.csv").is_file()
    for t in (1, 2):
        p = vtr("repeat", "--sim", scen, "--map", m, "--trial", t, "--json")
        assert p.returncode == 0, p.stderr
        res = strict_json(p.stdout)
        assert all(k in res for k in REQUIRED) and res["trial"] == t
        assert res["frames_per_s"] is None and res["ilc_params"]["lookahead"] == 5
        assert sorted(os.listdir(m / "trials" / f"{t:04d}")) == [
            "memory.csv", "steps.csv", "steps.meta.json", "summary.json"]
        strict_json((m / "trials" / f"{t:04d}" / "summary.json").read_text())
    p = vtr("report", "--map", m, "--out", tmp_path / "r", "--json")
    assert [r["trial"] for r in strict_json(p.stdout)["trials"]] == [1, 2]
    p = vtr("repeat", "--sim", scen, "--map", m, "--trial", 2)
    one_line_error(p, 1, "trial 2 exists", "--force")
    p = vtr("repeat", "--sim", scen, "--map", m, "--trial", 1, "--force")
    assert p.returncode == 0, p.stderr
    for repr_ in ("nan", "True", "False", "{", "}"):
        assert repr_ not in p.stdout, p.stdout
    assert "ilc: yes" in p.stdout and "frames_per_s" not in p.stdout
    assert "max_lateral_error_m: 0." in p.stdout  # metres to the millimetre
    assert "discarding trials 1-2" in p.stderr
    strict_json((m / "trials" / "0001" / "summary.json").read_text())
    p = vtr("report", "--map", m, "--out", tmp_path / "rep", "--json")
    assert p.returncode == 0, p.stderr
    assert [r["trial"] for r in strict_json(p.stdout)["trials"]] == [1]
    assert (tmp_path / "rep" / "error_vs_trial.png").is_file()
    one_line_error(vtr("report", "--map", m, "--out", tmp_path / "rep"), 1, "exists", "--force")


def test_bad_input_is_one_line_exit_1(tmp_path, scen):
    m = tmp_path / "map"
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL_SCENARIO.replace('kind = "side-slope"', 'kind = "lava"'))
    one_line_error(vtr("teach", "--sim", bad, "--map", m), 1, str(bad), "zones[0].kind", "lava")
    bad.write_text(SMALL_SCENARIO.replace("delay_s = 0.1\n", ""))
    one_line_error(vtr("teach", "--sim", bad, "--map", m), 1, str(bad), "[robot] delay_s")
    bad.write_text(SMALL_SCENARIO.replace("yaw_gain = 0.9", "yaw_gain = true"))
    one_line_error(vtr("teach", "--sim", bad, "--map", m), 1, "yaw_gain", "number")
    (tmp_path / "plain").mkdir()
    one_line_error(vtr("repeat", "--sim", scen, "--map", tmp_path / "plain", "--trial", 1), 1,
                   "not a vtr map", "vtr teach")
    assert vtr("teach", "--sim", scen, "--map", m).returncode == 0
    one_line_error(vtr("repeat", "--sim", scen, "--map", m, "--trial", 3), 1,
                   "needs trial 2", "--trial 1")
    doc = json.loads((m / "map.json").read_text())
    doc["version"] = MAP_VERSION + 1
    (m / "map.json").write_text(json.dumps(doc))
    one_line_error(vtr("repeat", "--sim", scen, "--map", m, "--trial", 1), 1, "newer",
                   "upgrade vtr")


def test_usage_errors_exit_2(tmp_path, scen):
    assert vtr("repeat", "--sim", scen, "--map", tmp_path / "m").returncode == 2
    assert vtr("repeat", "--sim", scen, "--map", tmp_path / "m", "--trial", 0).returncode == 2
    assert vtr("teach", "--sim", tmp_path / "missing.toml", "--map", "m").returncode == 2
    assert vtr("frobnicate").returncode == 2


def test_interventions_finish_degraded_exit_3(tmp_path):
    s = tmp_path / "tight.toml"
    s.write_text(SMALL_SCENARIO.replace("start_lateral_offset_m = 0.1",
                                        "start_lateral_offset_m = 0.1\ncorridor_m = 0.06"))
    m = tmp_path / "m"
    assert vtr("teach", "--sim", s, "--map", m).returncode == 0
    p = vtr("repeat", "--sim", s, "--map", m, "--trial", 1, "--speed", 2.0, "--json")
    assert p.returncode == 3, p.stderr
    res = json.loads(p.stdout)
    assert res["interventions"] > 0 and res["degraded"]
    assert (m / "trials" / "0001" / "summary.json").is_file()  # its data kept
    # every exit 3 says why and where, with ILC and without (issue 17 item 1)
    for extra in ((), ("--ilc", "off")):
        p = vtr("repeat", "--sim", s, "--map", m, "--trial", 1, "--speed", 2.0, "--force", *extra)
        line = degraded_warning(p)
        summary = strict_json((m / "trials" / "0001" / "summary.json").read_text())
        assert f"{summary['interventions']} interventions at steps" in line, line
        assert "vertices" in line and summary["degraded_causes"]


def test_module_entry_point_and_version():
    p = subprocess.run([sys.executable, "-m", "vtr_cli", "--version"], capture_output=True,
                       text=True)
    assert p.returncode == 0 and p.stdout.startswith("vtr, version")


def test_sample_experiment_one_through_the_command(tmp_path):
    m = tmp_path / "m"
    assert vtr("teach", "--sim", EXP1, "--map", m).returncode == 0
    first = last = None
    for t in range(1, 7):
        p = vtr("repeat", "--sim", EXP1, "--map", m, "--trial", t, "--json")
        assert p.returncode == 0, p.stderr
        last = json.loads(p.stdout)
        first = first or last
    assert first["max_lateral_error_m"] / last["max_lateral_error_m"] >= 3.0
    assert first["max_heading_error_deg"] / last["max_heading_error_deg"] >= 3.0


def strict_json(text: str):
    """Parse as RFC 8259 does: NaN and Infinity are not JSON (issue 16 item 14)."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def degraded_warning(p: subprocess.CompletedProcess) -> str:
    """The one WARNING line an exit 3 must print (issue 17 item 1)."""
    assert p.returncode == 3, (p.returncode, p.stderr)
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("vtr: WARNING: finished degraded")]
    assert len(lines) == 1, p.stderr
    return lines[0]


def test_ilc_check_exits_3_exactly_when_it_does_not_converge(tmp_path):
    """One rule, vtr repeat's: a radius of 1.05 or more does not converge (warned, refused by
    --safe, exit 3 here); below 1 converges, 1-1.05 is marginal (exit 0, says so)."""
    for name, ilc, verdict in (("forgets", "gamma_u = 0.9", "converges"),
                               ("paper", "gamma_u = 1.0", "marginal"),
                               ("aggressive", "gamma_l = 2.5\ngamma_h = 5.0", "does not converge")):
        s = tmp_path / f"{name}.toml"
        s.write_text(SMALL_SCENARIO + f"[ilc]\n{ilc}\n")
        m = tmp_path / name
        assert vtr("teach", "--sim", s, "--map", m).returncode == 0
        assert vtr("repeat", "--sim", s, "--map", m, "--trial", 1).returncode in (0, 3)
        p = vtr("ilc", "check", "--map", m, "--json")
        out = strict_json(p.stdout)
        assert out["verdict"].startswith(verdict), out
        if verdict == "does not converge":
            assert out["spectral_radius"] >= 1.05 and "spectral radius" in degraded_warning(p)
        else:
            assert p.returncode == 0 and out["spectral_radius"] < 1.05, p.stderr


def test_repeat_on_a_missing_map_names_the_folder(tmp_path, scen):
    one_line_error(vtr("repeat", "--sim", scen, "--map", tmp_path / "absent", "--trial", 1), 1,
                   "no such map folder", "vtr teach")
    assert not (tmp_path / "absent").exists()
    (tmp_path / "plain").mkdir()
    one_line_error(vtr("repeat", "--sim", scen, "--map", tmp_path / "plain", "--trial", 1), 1,
                   "not a vtr map")
    assert list((tmp_path / "plain").iterdir()) == []  # no lock file left in a foreign folder


def test_tuning_is_said_when_written_and_applied(tmp_path, scen):
    from vtr_cli.commands.ilc_tune import write_tuning

    m = tmp_path / "m"
    assert vtr("teach", "--sim", scen, "--map", m).returncode == 0
    write_tuning(m, {"law": "p", "lookahead": 3})
    p = vtr("repeat", "--sim", scen, "--map", m, "--trial", 1, "--json")
    assert p.returncode == 0, p.stderr
    assert "tuning.json" in p.stderr and "lookahead 5 -> 3" in p.stderr
    res = strict_json(p.stdout)
    assert res["ilc_params"]["lookahead"] == 3 and res["tuning_file"].endswith("tuning.json")
    p = vtr("report", "--map", m, "--out", tmp_path / "r", "--json")
    row = strict_json(p.stdout)["trials"][0]
    assert row["lookahead"] == 3 and row["tuned"] is True


def test_progress_is_a_line_per_ten_percent_on_stderr_when_not_a_terminal(monkeypatch, caplog,
                                                                           capsys):
    import logging

    from vtr_cli import cli

    monkeypatch.setattr(cli._Progress, "QUIET_S", 0.0)  # as if the run had lasted long
    progress = cli._Progress("repeat", "steps")
    progress.tty = False
    with caplog.at_level(logging.INFO, logger="vtr_cli"):
        for k in range(1, 301):
            progress(k, 300)
    lines = [r.getMessage() for r in caplog.records]
    assert [ln.split(":")[1].split("%")[0].strip() for ln in lines] == [
        str(p) for p in range(10, 101, 10)]
    assert "(300/300 steps" in lines[-1]
    assert capsys.readouterr().out == ""  # never on stdout
