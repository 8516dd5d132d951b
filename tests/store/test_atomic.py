import os
import stat
import subprocess
import sys

import pytest

from vtr_cli.errors import LockError
from vtr_cli.store.atomic import DIR_MODE, atomic_write_text, remove_dead_temps, staged_dir
from vtr_cli.store.lock import lock_path, map_lock


def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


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


def test_dead_temps_are_removed_by_their_exact_name(tmp_path):
    dead = dead_pid()
    (tmp_path / f".tmp-run-{dead}-abcd_123").mkdir()  # a killed staging of map "run"
    (tmp_path / f".tmp-run-{dead}-abcd_123" / "x").write_text("x")
    (tmp_path / f".tmp-run-{dead}-zzzzzzzz.mcap").write_text("x")  # a killed log of "run"
    # issue 16 item 9: the live staging folder of map "run-2024" (pid 2024 read from its name
    # would be dead), a file only looking like a temporary, and a link to a folder outside
    live = tmp_path / f".tmp-run-2024-{os.getpid()}-abcdefgh"
    live.mkdir()
    (tmp_path / ".tmp-run-notapid").write_text("x")
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "data").write_text("keep")
    (tmp_path / f".tmp-run-{dead}-linklink").symlink_to(outside)
    removed = remove_dead_temps(tmp_path, "run", ".mcap")
    assert sorted(p.name for p in removed) == [f".tmp-run-{dead}-zzzzzzzz.mcap"]
    removed = remove_dead_temps(tmp_path, "run")
    assert [p.name for p in removed] == [f".tmp-run-{dead}-abcd_123"]
    assert sorted(os.listdir(tmp_path)) == sorted(
        [live.name, ".tmp-run-notapid", "outside", f".tmp-run-{dead}-linklink"])
    assert (outside / "data").read_text() == "keep"


def test_staged_folders_follow_the_umask(tmp_path):
    # issue 16 item 8: mkdtemp makes 0700 folders; a map or trial is a folder like any other
    with staged_dir(tmp_path / "m") as tmp:
        (tmp / "x").write_text("1")
    (tmp_path / "plain").mkdir()
    mode = stat.S_IMODE((tmp_path / "m").stat().st_mode)
    assert mode == stat.S_IMODE((tmp_path / "plain").stat().st_mode) == DIR_MODE


def test_lock_refuses_a_second_holder(tmp_path):
    with map_lock(tmp_path):
        with pytest.raises(LockError, match=f"in use by vtr process {os.getpid()}"), \
                map_lock(tmp_path):
            pass
    with map_lock(tmp_path):  # released again
        pass


def test_lock_survives_a_swap_of_the_map_folder(tmp_path):
    # issue 16 item 10: teach --force swaps the whole folder; the lock must not go with it
    m = tmp_path / "m"
    m.mkdir()
    with map_lock(m):
        os.rename(m, tmp_path / "old")
        m.mkdir()
        with pytest.raises(LockError, match="in use"), map_lock(m):
            pass
    assert not lock_path(m).exists()  # the lock file exists only while it is held
    assert os.listdir(m) == []  # and nothing is left inside the folder (item 12)


def test_lock_file_never_followed_through_a_link(tmp_path):
    # issue 16 item 6: a lock file that is a link to someone's file is never truncated
    m = tmp_path / "m"
    m.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    lock_path(m).symlink_to(victim)
    with pytest.raises(LockError, match="symbolic link"), map_lock(m):
        pass
    assert victim.read_text() == "precious"
