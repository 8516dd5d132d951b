"""What a busy map's lock says: the refusal suggests --wait only to a command that has it
(teach's suggested an option teach lacks), and a run that waits says so once."""

import logging
import threading
import time

import pytest

from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.errors import LockError
from vtr_cli.store.lock import map_lock


def test_teach_on_a_map_in_use_does_not_suggest_an_option_it_lacks(tmp_path, small_scenario):
    with map_lock(tmp_path / "m"):
        with pytest.raises(LockError, match="in use by vtr process") as err:
            teach(TeachConfig(map_dir=tmp_path / "m", scenario_path=small_scenario))
    assert "--wait" not in str(err.value)
    with map_lock(tmp_path / "m"), pytest.raises(LockError, match=r"pass --wait SECONDS"):
        with map_lock(tmp_path / "m", wait_option="--wait"):
            pass


def test_a_wait_on_a_busy_map_says_what_it_waits_for(tmp_path, caplog):
    """``repeat --wait`` was silent while it waited: now one line names the holder and the
    longest it will wait."""
    held, release = threading.Event(), threading.Event()

    def hold():
        with map_lock(tmp_path / "m"):
            held.set()
            release.wait(10)

    th = threading.Thread(target=hold)
    th.start()
    held.wait(10)
    threading.Timer(0.3, release.set).start()
    t0 = time.monotonic()
    with caplog.at_level(logging.INFO, logger="vtr_cli"):
        with map_lock(tmp_path / "m", wait_s=30, wait_option="--wait"):
            pass
    th.join()
    waits = [r.getMessage() for r in caplog.records if "waiting up to 30 s" in r.getMessage()]
    assert len(waits) == 1 and time.monotonic() - t0 < 30
