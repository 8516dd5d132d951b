"""Experiences in the loop (issue 15): repeats in changing light, in the simulator and on logs.

The later light is mimicked by folding the grey levels above a threshold back down (``FOLD``:
what was brighter than it becomes darker), a change ORB is not invariant to (it is to any
monotonic one), as shading reversal is when the sun moves: a face brighter than its
surroundings at noon is darker at dusk. The teach pass sees the plain images; trial 1 folds
above 165 (the teach keyframes still match everywhere, with fewer inliers), trial 2 above 145,
where the teach keyframes no longer match the last third of the route. The acceptance runs with
the simulator's own light are in tests/test_experiences_light.py.
"""

import json
import shutil

import cv2
import numpy as np
import pytest

from tests.test_cli import vtr
from vtr_cli.repeat import RepeatConfig, repeat
from vtr_cli.sim.passcam import PassCamera
from vtr_cli.store.experiences import DEFAULT_PER_VERTEX, NOT_RELOCALIZED, TEACH
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import read_steps

FOLD = {1: 165, 2: 145}


class FoldedCamera(PassCamera):
    """A pass's camera whose repeat trials see the light of ``FOLD``."""

    def __init__(self, scenario, trial, *args, **kwargs):
        super().__init__(scenario, trial, *args, **kwargs)
        v = np.arange(256)
        t = FOLD.get(trial, 255)
        self.lut = np.where(v <= t, v, np.maximum(2 * t - v, 0)).astype(np.uint8)

    def __call__(self, t_s, st):
        return tuple(cv2.LUT(img, self.lut) for img in super().__call__(t_s, st))


@pytest.fixture(scope="module")
def dusk(sim_teach, tmp_path_factory):
    """Trials 1 and 2 with vision in the loop and experiences, each recorded: (folder, results,
    the map's experiences after each trial as (vertex, trial) pairs)."""
    d = tmp_path_factory.mktemp("dusk")
    shutil.copytree(sim_teach / "map", d / "map")
    results, after = [], []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("vtr_cli.repeat.PassCamera", FoldedCamera)
        for t in (1, 2):
            results.append(repeat(RepeatConfig(map_dir=d / "map", trial=t, record=d / f"t{t}.mcap",
                                               scenario_path=sim_teach / "s.toml")))
            after.append(load_map(d / "map").experiences)
    return d, results, after


def test_experiences_keep_a_repeat_in_later_light_localized(dusk):
    d, results, after = dusk
    for r in results:
        assert r.completed and r.interventions == 0
        assert r.localized_fraction >= 0.99  # the bound for every trial
        assert r.localization_error_p50_m <= 0.02  # the bound, against the truth
    vmap = load_map(d / "map")
    first, second = read_steps(vmap, 1), read_steps(vmap, 2)
    # trial 1 had only the teach keyframes; it added views where they matched poorly
    assert set(first["experience_id"]) <= {TEACH, NOT_RELOCALIZED}
    assert results[0].experiences_added > 0 and results[0].experiences_dropped == 0
    assert {e.trial for e in after[0].entries.values()} == {1}
    # trial 2 localized the last third of the route on them (the teach keyframes fail there)
    used = second.loc[second["experience_id"] >= 0, "experience_id"]
    assert len(used) > 0.2 * len(second)
    assert set(used) <= set(after[0].entries) | set(after[1].entries)
    store = after[1]
    assert all(len(es) <= DEFAULT_PER_VERTEX for es in store.by_vertex.values())
    assert results[1].experiences_total == len(store)
    assert results[1].experiences_bytes == store.bytes
    assert sum(e.matched_frames for e in store.entries.values()) == len(used)


def test_the_teach_keyframes_alone_lose_the_later_light(dusk, sim_teach, tmp_path):
    """The comparison: trial 2's recorded frames against the teach keyframes only."""
    d, results, _ = dusk
    shutil.copytree(sim_teach / "map", tmp_path / "map")
    r = vtr("repeat", d / "t2.mcap", "--map", tmp_path / "map", "--trial", 1,
            "--experiences", 0, "--json")
    out = json.loads(r.stdout)
    # the figure for a repeat at dusk against the teach keyframes: >= 10 % lost
    assert out["frames_localized"] <= 0.9 * out["frames"]
    assert not (tmp_path / "map" / "experiences").exists()


def test_recorded_repeats_build_experiences_one_after_the_other(dusk, sim_teach, tmp_path):
    """`vtr repeat LOG` on the recorded trials, in order, builds the experiences the loop did."""
    d, _, _ = dusk
    m = shutil.copytree(sim_teach / "map", tmp_path / "map")
    runs = [json.loads(vtr("repeat", d / f"t{t}.mcap", "--map", m, "--trial", t,
                           "--json").stdout) for t in (1, 2)]
    assert runs[0]["experiences_added"] > 0
    assert runs[1]["frames_lost"] == 0 and runs[1]["frames_localized"] >= 0.99 * runs[1]["frames"]
    steps = read_steps(load_map(m), 2)
    assert (steps["experience_id"] >= 0).mean() > 0.2
    info = json.loads(vtr("info", "--map", m, "--json").stdout)
    assert info["experiences_total"] == runs[1]["experiences_total"] > 0
    assert info["experiences_bytes"] == sum(v["bytes"] for v in info["experiences"])
    assert {e["trial"] for v in info["experiences"] for e in v["experiences"]} <= {1, 2}
    text = vtr("info", "--map", m).stdout
    assert f"experiences: {info['experiences_total']} at" in text
