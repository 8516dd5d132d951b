"""``repeat --trial 1 --force`` discards the experiences of the trials it discards: the new
trial 1 neither relocalizes against them nor keeps them (issue 26, defect 4)."""

import json
import shutil

import pytest

from tests.helpers.cli import vtr
from tests.helpers.paths import SAMPLE, shared
from vtr_cli.store.mapstore import load_map
from vtr_cli.store.trials import read_steps


def _repeat(log, m, trial, *extra):
    p = vtr("repeat", log, "--map", m, "--trial", trial, "--json", *extra)
    assert p.returncode in (0, 3), p.stderr
    return json.loads(p.stdout)


def _discards_their_experiences(log, m):
    for t in (1, 2):
        _repeat(log, m, t)
    old = load_map(m).experiences
    assert len(old) > 0, "the repeats added experiences (what this test discards)"
    old_ids = set(old.entries)
    out = _repeat(log, m, 1, "--force")
    assert out["discarded_trials"] == [1, 2]
    vmap = load_map(m)
    kept = set(vmap.experiences.entries)
    assert not kept & old_ids, "experiences of discarded trials kept"
    used = set(read_steps(vmap, 1)["experience_id"].astype(int))
    assert not used & old_ids, "the new trial 1 relocalized against discarded views"
    # without experiences in the new run (--experiences 0) they go all the same
    out = _repeat(log, m, 1, "--force", "--experiences", 0)
    assert len(load_map(m).experiences) == 0 and out["experiences_dropped"] == len(kept)


def test_force_discards_the_experiences_of_the_sample_trials(sample_teach, tmp_path):
    m = shutil.copytree(sample_teach[0], tmp_path / "m")
    _discards_their_experiences(SAMPLE / "exp1-repeat.mcap", m)


@pytest.mark.parametrize("seq", ["kitti-straight"])
def test_force_discards_the_experiences_of_kitti_trials(seq, kitti_even_map, tmp_path):
    from vtr_cli.commands.convert import ConvertConfig, convert

    log = tmp_path / "odd.mcap"
    convert(ConvertConfig("kitti", shared(seq), log, first=1, every=2))
    m = shutil.copytree(kitti_even_map, tmp_path / "m")
    _discards_their_experiences(log, m)
