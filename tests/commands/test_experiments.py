"""The paper's two experiments (section V) on the sample scenarios and on other seeds.

Experiment 1: 6 trials at 0.35 m/s with gamma_u = 1 cut the maximum lateral and heading errors
by at least 3x. Experiment 2: speed raised from 0.35 to 1.0 m/s over 10 trials; compared with a
1.0 m/s run without ILC (which leaves the 0.5 m corridor), at least 3x lower maximum errors and
no intervention.
"""

from pathlib import Path

import pytest

from tests.helpers.marks import full_only_seeds
from tests.helpers.paths import EXP1, EXP2
from tests.helpers.scenarios import with_seed
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach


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


@pytest.mark.parametrize("seed", [None, *full_only_seeds(21, 37)])
def test_norm_optimal_learns_faster_on_experiment_1(tmp_path, seed):
    """Past the start blend (the random start offset bounds the whole-trial maximum from below,
    for every law): norm-optimal cuts the maximum lateral error by >= 5x in 6 trials, most of it
    in one trial, converging monotonically; the check finds its map convergent."""
    scen = scenario(tmp_path, EXP1, seed)
    runs = trials(scen, tmp_path / "no", 6, law="norm-optimal")
    paper = trials(scen, tmp_path / "p", 2)
    ic = [r.max_lateral_error_after_ic_m for r in runs]
    rms = [r.rms_lateral_error_after_ic_m for r in runs]
    assert all(r.interventions == 0 for r in runs)
    assert ic[0] / ic[-1] >= 5.0  # measured 22x on the sample seed
    assert ic[1] < 0.5 * paper[1].max_lateral_error_after_ic_m  # trial 2: 0.08 m vs 0.23 m
    assert all(b <= a + 0.005 for a, b in zip(rms[:-1], rms[1:], strict=True))  # monotonic, noise
    assert runs[-1].convergence_spectral_radius < 1.0


def test_speed_auto_reaches_one_metre_per_second(tmp_path):
    """The paper's experiment 2 done by vtr: --speed auto from the teach speed (0.35 m/s)."""
    from vtr_cli.commands.repeat import SpeedAuto

    runs = trials(EXP2, tmp_path / "m", 10, speed_auto=SpeedAuto())
    speeds = [r.speed_mps for r in runs]
    assert speeds[0] == 0.35 and max(speeds) == 1.0 and speeds.index(1.0) <= 9
    assert all(b >= a for a, b in zip(speeds[:-1], speeds[1:], strict=True))
    assert all(r.interventions == 0 for r in runs)


@pytest.mark.parametrize("seed", [None, *full_only_seeds(21, 37)])
def test_norm_optimal_learns_to_go_fast_on_experiment_2(tmp_path, seed):
    """Speed raised every trial 0.35 -> 1.0 m/s. A law that corrects fully for the last trial
    needs the memory applied at the new speed (the speed schedule): with it, norm-optimal is
    >= 5x below the run without ILC at the same speed by trial 6 (0.71 m/s) and at 1.0 m/s,
    and the paper's law, with its gains kept the same in time (``ilc.eq2_gains``), is within
    issue 14's 0.10 m there too; without it, it trails every speed step (0.17 m at 1.0 m/s
    on the sample seed, measured)."""
    scen = scenario(tmp_path, EXP2, seed)
    runs = trials(scen, tmp_path / "no", 10, law="norm-optimal")
    paper = trials(scen, tmp_path / "p", 10)
    ic = [r.max_lateral_error_after_ic_m for r in runs]
    assert all(r.interventions == 0 for r in runs + paper)
    for t in (6, 10):
        alone = trials(scen, tmp_path / f"no-ilc-{t}", 1, ilc=False,
                       speed_mps=runs[t - 1].speed_mps)[0]
        assert alone.max_lateral_error_after_ic_m / ic[t - 1] >= 5.0  # 11x and 7.6x (sample)
    assert ic[-1] < 0.08 and paper[-1].max_lateral_error_after_ic_m <= 0.10
    scen_off = tmp_path / "unscheduled.toml"
    scen_off.write_text(scen.read_text() + "\n[ilc]\nspeed_schedule = false\n")
    unscheduled = trials(scen_off, tmp_path / "no-off", 10, law="norm-optimal")
    assert ic[-1] < 0.6 * unscheduled[-1].max_lateral_error_after_ic_m
