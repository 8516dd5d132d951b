"""Safe learning: the convergence check warns of (and with --safe refuses) a diverging update;
a non-repeating disturbance is not learned into a drift with gamma_u < 1."""

import json

import numpy as np

from tests.helpers.cli import vtr
from tests.helpers.scenarios import RANDOM, SMALL_SCENARIO
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import read_memory

GREEDY = SMALL_SCENARIO + "[ilc]\ngamma_l = 2.5\ngamma_h = 5.0\n"


def test_a_diverging_update_is_flagged_and_refused_with_safe(tmp_path):
    s = tmp_path / "greedy.toml"
    s.write_text(GREEDY)
    for name in ("learn", "safe"):
        teach(TeachConfig(map_dir=tmp_path / name, scenario_path=s))
    # without --safe it learns, warns, and the errors do grow, as the check predicted
    first = repeat(RepeatConfig(map_dir=tmp_path / "learn", scenario_path=s, trial=1))
    assert first.convergence_spectral_radius > 2 and not first.update_refused
    third = [repeat(RepeatConfig(map_dir=tmp_path / "learn", scenario_path=s, trial=t))
             for t in (2, 3)][-1]
    assert third.max_lateral_error_after_ic_m > 1.3 * first.max_lateral_error_after_ic_m
    p = vtr("ilc", "check", "--map", tmp_path / "learn", "--json")
    assert p.returncode == 3 and json.loads(p.stdout)["verdict"] == "does not converge"

    p = vtr("repeat", "--sim", s, "--map", tmp_path / "safe", "--trial", 1, "--safe", "--json")
    assert p.returncode == 3, p.stderr  # stored, degraded
    assert "would not converge" in p.stderr and "refused" in p.stderr
    out = json.loads(p.stdout)
    assert out["update_refused"] and out["convergence_spectral_radius"] > 2
    assert np.all(read_memory(load_map(tmp_path / "safe"), 1).omega_ff_radps == 0.0)


def test_default_gains_are_not_refused(tmp_path):
    s = tmp_path / "s.toml"
    s.write_text(SMALL_SCENARIO)
    teach(TeachConfig(map_dir=tmp_path / "m", scenario_path=s))
    p = vtr("repeat", "--sim", s, "--map", tmp_path / "m", "--trial", 1, "--safe", "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert not out["update_refused"] and out["convergence_spectral_radius"] < 1.05
    p = vtr("ilc", "check", "--map", tmp_path / "m")
    assert p.returncode == 0 and "spectral_radius" in p.stdout


def test_forgetting_keeps_a_random_disturbance_from_drifting_in(tmp_path):
    """The slope's size and side are drawn anew every trial: nothing repeats. With gamma_u = 1
    the feedforward random-walks away; with gamma_u = 0.5 it stays bounded, and so do errors."""
    assert RANDOM != SMALL_SCENARIO
    ff, rms = {}, {}
    for gu in (1.0, 0.5):
        s = tmp_path / f"s{gu}.toml"
        s.write_text(RANDOM + f"[ilc]\ngamma_u = {gu}\n")
        m = tmp_path / f"m{gu}"
        teach(TeachConfig(map_dir=m, scenario_path=s))
        ff[gu], rms[gu] = [], []
        for t in range(1, 21):
            r = repeat(RepeatConfig(map_dir=m, scenario_path=s, trial=t))
            rms[gu].append(r.rms_lateral_error_m)
            ff[gu].append(np.sqrt(np.mean(read_memory(load_map(m), t).omega_ff_radps ** 2)))
    drift, bounded = np.degrees(ff[1.0]), np.degrees(ff[0.5])
    # measured: 5.1 -> 12 deg/s RMS over 20 trials, against 5-10 deg/s
    assert np.mean(drift[-5:]) > 1.8 * drift[0]
    assert np.mean(drift[-5:]) > 1.5 * np.mean(bounded[-5:])
    assert np.max(bounded) < 2.5 * np.mean(bounded[:3])
    assert max(rms[0.5]) < 0.35


def test_norm_optimal_stays_bounded_on_a_random_disturbance(tmp_path):
    """Its R weight is the forgetting: the feedforward stays bounded over 20 trials (the P law
    with gamma_u = 1 drifts, test above)."""
    s = tmp_path / "s.toml"
    s.write_text(RANDOM)
    teach(TeachConfig(map_dir=tmp_path / "m", scenario_path=s))
    ff, rms = [], []
    for t in range(1, 21):
        r = repeat(RepeatConfig(map_dir=tmp_path / "m", scenario_path=s, trial=t,
                                law="norm-optimal"))
        rms.append(r.rms_lateral_error_m)
        ff.append(np.sqrt(np.mean(read_memory(load_map(tmp_path / "m"), t).omega_ff_radps ** 2)))
    ff = np.degrees(ff)
    # bounded as the P law with forgetting is (above), not drifting as it does without
    assert np.mean(ff[-5:]) < 1.5 * np.mean(ff[:5]) and ff.max() < 2.5 * np.mean(ff[:3])
    assert max(rms) < 0.35
