"""The step tables of the simulator's closed loop (truth-localized and with vision) and of its
recorded log repeated, byte for byte as frozen before the one step loop (issue 26): the move
of both drive loops into ``vtr_cli.loop`` changes no step. Read from the session fixtures'
trials (no run of its own). The sample log, KITTI and loss tables are checked where their
tests repeat them (tests/loop/test_logsource_replay.py, tests/loop/test_logsource_loss.py)."""

from __future__ import annotations

from tests.helpers.golden import assert_golden
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import STEPS_FILE, trial_dir


def _steps(map_dir, trial: int = 1):
    return trial_dir(load_map(map_dir), trial) / STEPS_FILE


def test_sim_truth_localized_steps_are_frozen(sim_trial):
    assert_golden("sim-truth.csv", _steps(sim_trial / "map"))


def test_sim_vision_steps_are_frozen(sim_vision_trial):
    _, sim_map, _ = sim_vision_trial
    assert_golden("sim-vision.csv", _steps(sim_map))


def test_recorded_sim_trial_repeated_as_a_log_is_frozen(replay):
    _, _, log_map, runs = replay
    assert all(p.returncode in (0, 3) for p in runs), [p.stderr for p in runs]
    assert_golden("sim-log-trial1.csv", _steps(log_map, 1), whole=False)
    assert_golden("sim-log-trial2.csv", _steps(log_map, 2), whole=False)
