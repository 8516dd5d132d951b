"""The paper's two experiments (section V) on the sample scenarios and on other seeds.

Experiment 1: 6 trials at 0.35 m/s with gamma_u = 1 cut the maximum lateral and heading errors
by at least 3x. Experiment 2: speed raised from 0.35 to 1.0 m/s over 10 trials; compared with a
1.0 m/s run without ILC (which leaves the 0.5 m corridor), at least 3x lower maximum errors and
no intervention.
"""

from pathlib import Path

import pytest

from tests.conftest import EXP1, EXP2, with_seed
from vtr_cli.repeat import RepeatConfig, repeat
from vtr_cli.teach import TeachConfig, teach


def scenario(tmp_path: Path, sample: Path, seed: int | None) -> Path:
    if seed is None:
        return sample
    p = tmp_path / f"{sample.stem}-seed{seed}.toml"
    p.write_text(with_seed(sample.read_text(), seed))
    return p


def trials(scen: Path, map_dir: Path, n: int, **kw) -> list:
    teach(TeachConfig(map_dir=map_dir, scenario_path=scen))
    return [repeat(RepeatConfig(map_dir=map_dir, scenario_path=scen, trial=t, **kw))
            for t in range(1, n + 1)]


@pytest.mark.parametrize("seed", [None, 21, 37])
def test_experiment_1_side_slope(tmp_path, seed):
    runs = trials(scenario(tmp_path, EXP1, seed), tmp_path / "m", 6)
    first, last = runs[0], runs[-1]
    assert all(r.interventions == 0 and r.completed for r in runs)
    assert first.max_lateral_error_m / last.max_lateral_error_m >= 3.0
    assert first.max_heading_error_deg / last.max_heading_error_deg >= 3.0
    # learning, not luck: RMS errors fall too, and the last trial is the best past the start
    assert last.rms_lateral_error_m < 0.5 * first.rms_lateral_error_m
    assert last.max_lateral_error_after_ic_m < 0.1


@pytest.mark.parametrize("seed", [None, 21])
def test_experiment_2_learning_to_go_fast(tmp_path, seed):
    scen = scenario(tmp_path, EXP2, seed)
    runs = trials(scen, tmp_path / "learned", 10)
    assert [r.speed_mps for r in runs][::9] == [0.35, 1.0]
    assert all(r.interventions == 0 for r in runs)
    baseline = trials(scen, tmp_path / "no-ilc", 1, speed_mps=1.0)[0]
    assert baseline.interventions > 0 and baseline.degraded
    last = runs[-1]
    assert baseline.max_lateral_error_m / last.max_lateral_error_m >= 3.0
    assert baseline.max_heading_error_deg / last.max_heading_error_deg >= 3.0
