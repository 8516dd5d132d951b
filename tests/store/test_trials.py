import numpy as np
import pandas as pd
import pytest

from vtr_cli.errors import IlcMemoryError, MapFormatError, TrialError
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.table import dump_table
from vtr_cli.store.trials import (
    Memory,
    list_trials,
    read_memory,
    read_steps,
    read_summary,
    trial_dir,
    trials_to_discard,
    write_trial,
)


def test_numbering_rules(tmp_path):
    assert trials_to_discard([], 1, False, tmp_path) == []
    assert trials_to_discard([1, 2], 3, False, tmp_path) == []
    with pytest.raises(TrialError, match="trial 4 needs trial 3 first.*--trial 3"):
        trials_to_discard([1, 2], 4, False, tmp_path)
    with pytest.raises(TrialError, match="no trials yet.*--trial 1"):
        trials_to_discard([], 2, False, tmp_path)
    with pytest.raises(TrialError, match="exists; pass --force"):
        trials_to_discard([1, 2, 3], 2, False, tmp_path)
    assert trials_to_discard([1, 2, 3], 2, True, tmp_path) == [2, 3]
    with pytest.raises(TrialError, match="start at 1"):
        trials_to_discard([], 0, False, tmp_path)


def steps_frame(n=5) -> pd.DataFrame:
    return pd.DataFrame({
        "step": range(n), "time_s": np.arange(n) * 0.1, "vertex": range(n),
        "distance_m": np.arange(n) * 0.2, "longitudinal_error_m": 0.0,
        "lateral_error_m": np.linspace(0, 0.1, n), "heading_error_rad": 0.01,
        "speed_mps": 0.35, "omega_fb_radps": 0.0, "omega_ff_radps": 0.0,
        "omega_cmd_radps": 0.0, "status": "localized",
    })


def test_trial_round_trip_and_memory_identity(small_map):
    vmap = load_map(small_map)
    n = len(vmap.vertices)
    rng = np.random.default_rng(0)
    mem = Memory(vmap.info.map_id, 1, rng.normal(size=n), rng.normal(size=n),
                 np.full(n, np.nan), np.full(n, 0.35), "p", {"gamma_u": 1.0})
    write_trial(vmap, 1, {"speed_mps": 0.35}, steps_frame(), mem)
    assert list_trials(vmap) == [1]
    got = read_memory(vmap, 1)
    np.testing.assert_array_equal(got.omega_ff_radps, mem.omega_ff_radps)
    np.testing.assert_array_equal(got.lateral_error_m, mem.lateral_error_m)
    assert np.isnan(got.heading_error_rad).all()
    np.testing.assert_array_equal(got.speed_mps, mem.speed_mps)
    assert read_summary(vmap, 1)["speed_mps"] == 0.35
    pd.testing.assert_frame_equal(read_steps(vmap, 1), steps_frame())
    assert read_memory(vmap, 0).omega_ff_radps.tolist() == [0.0] * n

    # a memory copied in from another map is refused by its identity
    f = trial_dir(vmap, 1) / "memory.csv"
    f.write_text(f.read_text().replace(vmap.info.map_id, "another-map"))
    with pytest.raises(IlcMemoryError, match="ILC memory of another map"):
        read_memory(vmap, 1)


def test_version_1_memory_reads_with_unknown_learning_speeds(small_map):
    """Memories written before the speed schedule (v1, no speed_mps) still read: their
    feedforward applies as is."""
    vmap = load_map(small_map)
    n = len(vmap.vertices)
    mem = Memory(vmap.info.map_id, 1, np.full(n, 0.1), np.zeros(n), np.zeros(n),
                 np.full(n, 0.35))
    write_trial(vmap, 1, {"speed_mps": 0.35}, steps_frame(), mem)
    f = trial_dir(vmap, 1) / "memory.csv"
    meta = {"map_id": vmap.info.map_id, "trial": 1, "law": "p", "params": {}, "rows": n}
    frame = pd.DataFrame({"vertex_id": range(n), "omega_ff_radps": 0.1, "lateral_error_m": 0.0,
                          "heading_error_rad": 0.0})
    f.write_text(dump_table("vtr-ilc-memory", 1, meta, frame))
    got = read_memory(vmap, 1)
    assert np.isnan(got.speed_mps).all()
    np.testing.assert_array_equal(got.omega_ff_radps, np.full(n, 0.1))


def test_half_written_trial_folders_are_not_trials(small_map):
    vmap = load_map(small_map)
    (vmap.trials_dir / ".tmp-0001-abc").mkdir()  # staged, never renamed into place
    assert list_trials(vmap) == []
    (vmap.trials_dir / "0002").mkdir()  # no summary: damaged after it was written
    with pytest.raises(MapFormatError, match="0002/summary.json: missing"):
        list_trials(vmap)
