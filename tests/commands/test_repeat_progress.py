"""The progress of a simulator repeat with vision in the loop (issue 28: it counted 1,134 steps
for a 1,166-step trial, and read 100 % while the trial went on)."""

import shutil

from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import read_steps


def test_the_progress_ends_at_the_trial_s_real_step_count(sim_teach, tmp_path):
    vmap = shutil.copytree(sim_teach / "map", tmp_path / "map")
    calls: list[tuple[int, int]] = []
    repeat(RepeatConfig(map_dir=vmap, scenario_path=sim_teach / "s.toml", trial=1,
                        progress=lambda done, total: calls.append((done, total))))
    steps = len(read_steps(load_map(vmap), 1))
    assert calls, "no progress reported"
    assert calls[-1] == (steps, steps)  # the real count, not the route length at the speed
    # while it runs the total is an estimate: never passed, and 100 % only once it is over
    assert all(0 <= done < total for done, total in calls[:-1]), calls[-5:]
    dones = [done for done, _ in calls]
    assert dones == sorted(dones)
