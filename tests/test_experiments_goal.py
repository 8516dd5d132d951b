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

import os
from pathlib import Path

import pytest

from tests.conftest import EXP2, with_seed
from vtr_cli.repeat import RepeatConfig, SpeedAuto, repeat
from vtr_cli.teach import TeachConfig, teach

FULL = os.environ.get("VTR_TEST_ALL") == "1"
GOAL_M = 0.10  # issue 14: every law, past the start blend, trials 6-10
GOAL_NORM_OPTIMAL_M = 0.05  # issue 14: norm-optimal
CREEP = 1.2  # issue 14: no more than 20 % up while held at 1.0 m/s

# a Husky-like robot on a winding 45 m route: tighter bends than the samples (up to 0.4 1/m,
# 23 deg/s at 1.0 m/s), a moderate side-slope falling to the left across a bend, and sand
UNSEEN_WINDING = """\
name = "unseen-winding-slope"
seed = 5
[path]
segments = [[6.0, 0.0], [4.0, -0.35], [3.0, 0.0], [5.0, 0.2], [4.0, 0.0], [3.0, 0.4],
            [5.0, -0.15], [4.0, 0.0], [4.0, -0.3], [7.0, 0.0]]
teach_speed_mps = 0.3
[robot]
control_rate_hz = 10
lag_s = 0.35
delay_s = 0.1
yaw_gain = 0.85
understeer = 0.4
max_yaw_rate_dps = 60
[[zones]]
kind = "side-slope"
from_m = 20.0
to_m = 29.0
slope_deg = -9.0
ramp_m = 2.0
[[zones]]
kind = "sand"
from_m = 12.0
to_m = 22.0
yaw_gain = 0.8
speed_gain = 0.92
[localization]
lateral_noise_m = 0.005
heading_noise_deg = 0.2
[repeat]
speed_mps = 1.0
start_lateral_offset_m = 0.1
"""

# a heavy robot (more delay and lag, strong understeer, a 50 deg/s limit) on a gentle 60 m
# route: a slope across a right bend and a gravel patch
UNSEEN_HEAVY = """\
name = "unseen-gentle-heavy"
seed = 11
[path]
segments = [[10.0, 0.0], [8.0, 0.12], [6.0, 0.0], [6.0, -0.18], [10.0, 0.0], [8.0, 0.1],
            [12.0, 0.0]]
teach_speed_mps = 0.35
[robot]
control_rate_hz = 10
lag_s = 0.45
delay_s = 0.2
yaw_gain = 0.8
understeer = 0.6
max_yaw_rate_dps = 50
accel_mps2 = 0.4
slope_yaw_per_m = 1.0
[[zones]]
kind = "side-slope"
from_m = 24.0
to_m = 34.0
slope_deg = 7.0
ramp_m = 2.5
[[zones]]
kind = "sand"
from_m = 40.0
to_m = 52.0
yaw_gain = 0.85
speed_gain = 0.95
[localization]
lateral_noise_m = 0.005
heading_noise_deg = 0.2
[repeat]
speed_mps = 1.0
start_lateral_offset_m = 0.1
corridor_m = 0.5
"""

ROUTES = {"exp2": None, "unseen-winding": UNSEEN_WINDING, "unseen-heavy": UNSEEN_HEAVY}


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
