"""Issue 15's acceptance: both sample experiments in the simulator's own light, taught at 11:00
and repeated 8 trials an hour apart (to 19:00) with vision in the loop and experiences.

Every trial localizes >= 99 % of its frames with a median lateral estimate error <= 2 cm against
the simulator's truth, and ILC still cuts the true maximum lateral error >= 3x (the issue's
figures). The 8 trials of both experiments take many minutes: VTR_TEST_ALL=1 (make test-all).
The default suite runs a lighter version that can fail as well
(tests/commands/test_repeat_experiences.py: the small scenario taught at 11:00 and repeated at
16:00, 17:00 and 18:00).
"""

import os
import shutil

import pytest

from tests.helpers.paths import EXP1, EXP2
from vtr_cli.commands.record import RecordConfig, record
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach

FULL = os.environ.get("VTR_TEST_ALL") == "1"
LIGHT = "\n[light]\ntime_of_day_h = 11.0\nhours_per_trial = 1.0\n"


def taught(tmp_path, text: str):
    scen = tmp_path / "s.toml"
    scen.write_text(text)
    record(RecordConfig(scen, tmp_path / "teach.mcap", rate_hz=5.0))
    teach(TeachConfig(map_dir=tmp_path / "map", log=tmp_path / "teach.mcap"))
    return scen, tmp_path / "map"


def check_trials(results) -> None:
    for r in results:
        assert r.completed and r.interventions == 0, r.trial
        assert r.localized_fraction >= 0.99, (r.trial, r.localized_fraction)  # the issue's
        assert r.localization_error_p50_m <= 0.02, r.trial  # the bound, vs the truth


@pytest.mark.skipif(not FULL, reason="8 vision trials of both experiments: VTR_TEST_ALL=1")
@pytest.mark.parametrize("sample", [EXP1, EXP2], ids=["exp1", "exp2"])
def test_eight_trials_from_noon_to_dusk(tmp_path, sample):
    scen, m = taught(tmp_path, sample.read_text() + LIGHT)
    results = [repeat(RepeatConfig(map_dir=m, scenario_path=scen, trial=t)) for t in range(1, 9)]
    check_trials(results)
    if sample == EXP1:  # at one speed: trial 1 against trial 8
        first = results[0].true_max_lateral_error_m
    else:  # speeding up: trial 8's speed without ILC (as commands/test_experiments.py compares)
        # (its localization the truth plus noise: the control error, whatever the light)
        fresh = shutil.copytree(m, tmp_path / "no-ilc")
        first = repeat(RepeatConfig(map_dir=fresh, scenario_path=scen, trial=1, ilc=False,
                                    localization="truth", force=True,
                                    speed_mps=results[-1].speed_mps)).max_lateral_error_m
    assert first / results[-1].true_max_lateral_error_m >= 3.0  # the factor
