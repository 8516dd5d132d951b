"""Issue 14's goal: learning at 1.0 m/s from trial 1, on the sample experiments and on routes
the project was not tuned on (truth localization).

10 trials at 1.0 m/s from a cold start (trial 1 intervenes several times): no law intervenes
after trial 5, and past the start blend every law's maximum lateral error stays within
0.10 m in trials 6-10, norm-optimal's within 0.05 m. Experiment 1 is not among them: at 1.0
m/s its side-slope yaws the robot faster than it can turn (``tests/sim/test_drive_limits.py``).
With ``--speed auto`` from the teach speed, once at 1.0 m/s and held there for 6 trials, no
law's past-blend maximum creeps up by more than 20 % (the mean of the last three held trials
against the first three: one trial's maximum varies by about a third with its random start
offset, so a single trial against another would test that, not a creep).

The default run checks the paper's law on experiment 2 and one unseen route (it can fail);
``VTR_TEST_ALL=1`` runs every law on every route, with other seeds.
"""

from pathlib import Path

import pytest

from tests.helpers.marks import FULL
from tests.helpers.paths import EXP2
from tests.helpers.scenarios import GOAL_M, GOAL_NORM_OPTIMAL_M, ROUTES, with_seed
from vtr_cli.commands.repeat import RepeatConfig, SpeedAuto, repeat
from vtr_cli.commands.teach import TeachConfig, teach

CREEP = 1.2  # issue 14: no more than 20 % up while held at 1.0 m/s


def _scenario(tmp_path: Path, route: str, seed: int | None) -> Path:
    text = EXP2.read_text() if ROUTES[route] is None else ROUTES[route]
    p = tmp_path / f"{route}.toml"
    p.write_text(text if seed is None else with_seed(text, seed))
    return p


def _trials(scen: Path, map_dir: Path, n: int, **kw) -> list:
    teach(TeachConfig(map_dir=map_dir, scenario_path=scen))
    return [repeat(RepeatConfig(map_dir=map_dir, scenario_path=scen, trial=t,
                                localization="truth", **kw)) for t in range(1, n + 1)]


def _cases(default: list[tuple]) -> list:
    if not FULL:
        return default
    return [(law, route, seed) for law in ("p", "q-filtered", "norm-optimal")
            for route in ROUTES for seed in (None, 21, 37)]


@pytest.mark.parametrize("law, route, seed", _cases([("p", "exp2", None),
                                                     ("p", "unseen-winding", None)]))
def test_ten_trials_at_one_metre_per_second_from_a_cold_start(tmp_path, law, route, seed):
    runs = _trials(_scenario(tmp_path, route, seed), tmp_path / "m", 10, law=law, speed_mps=1.0)
    assert runs[0].interventions > 0  # a cold start at 1.0 m/s: learning through them
    assert [r.interventions for r in runs[5:]] == [0] * 5
    goal = GOAL_NORM_OPTIMAL_M if law == "norm-optimal" else GOAL_M
    assert max(r.max_lateral_error_after_ic_m for r in runs[5:]) <= goal


@pytest.mark.parametrize("law, route, seed", _cases([("p", "exp2", None)]))
def test_held_at_one_metre_per_second_no_law_creeps(tmp_path, law, route, seed):
    runs = _trials(_scenario(tmp_path, route, seed), tmp_path / "m", 13, law=law,
                   speed_auto=SpeedAuto())
    speeds = [r.speed_mps for r in runs]
    first = speeds.index(1.0)
    held = runs[first:first + 6]
    assert len(held) == 6 and all(r.speed_mps == 1.0 for r in held)
    err = [r.max_lateral_error_after_ic_m for r in held]
    assert sum(err[3:]) / 3 <= CREEP * sum(err[:3]) / 3
