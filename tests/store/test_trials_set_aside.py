"""Trials a ``repeat --force`` set aside and did not drop (killed between the discard and the
new trial's write) are not gone: the commands that read a map's trials say so, and how they
come back, instead of only 'no trials yet'."""

import logging
import os

from tests.store.test_trials import _three_trials
from vtr_cli.store.trials import discard_trials, list_trials


def test_trials_set_aside_are_named_by_the_readers(small_map, caplog):
    vmap = _three_trials(small_map)
    discard_trials(vmap, [1, 2, 3])
    with caplog.at_level(logging.WARNING):
        assert list_trials(vmap) == []
    said = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert said == [f"{vmap.trials_dir}: trials 1-3 are set aside by a `vtr repeat --force` "
                    f"(process {os.getpid()}), running or killed: the next `vtr repeat` on "
                    "this map restores them if it was killed before its trial was written"]


def test_a_map_with_nothing_set_aside_says_nothing(small_map, caplog):
    vmap = _three_trials(small_map)
    with caplog.at_level(logging.WARNING):
        assert list_trials(vmap) == [1, 2, 3]
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
