import os

import pytest

from vtr_cli.errors import LockError
from vtr_cli.store.atomic import atomic_write_text, remove_stale_temps, staged_dir
from vtr_cli.store.lock import map_lock


def test_atomic_write_replaces_whole_file(tmp_path):
    f = tmp_path / "a.txt"
    atomic_write_text(f, "old")
    atomic_write_text(f, "new")
    assert f.read_text() == "new"
    assert os.listdir(tmp_path) == ["a.txt"]


def test_staged_dir_failure_keeps_the_old_folder(tmp_path):
    final = tmp_path / "trial"
    with staged_dir(final) as tmp:
        (tmp / "x").write_text("1")
    with pytest.raises(RuntimeError), staged_dir(final) as tmp:
        (tmp / "x").write_text("2")
        raise RuntimeError("crash while writing")
    assert (final / "x").read_text() == "1"
    assert sorted(os.listdir(tmp_path)) == ["trial"]


def test_stale_temps_are_removed(tmp_path):
    (tmp_path / ".tmp-abc").mkdir()
    (tmp_path / ".tmp-file").write_text("x")
    (tmp_path / "keep").write_text("x")
    remove_stale_temps(tmp_path)
    assert os.listdir(tmp_path) == ["keep"]


def test_lock_refuses_a_second_holder(tmp_path):
    with map_lock(tmp_path):
        with pytest.raises(LockError, match=f"in use by vtr process {os.getpid()}"), \
                map_lock(tmp_path):
            pass
    with map_lock(tmp_path):  # released again
        pass
