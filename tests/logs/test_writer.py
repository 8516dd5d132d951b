"""The log writer: the rename into place is made durable, and a log never finished leaves
nothing behind (issue 16 item 12)."""

import os

import numpy as np
import pytest

import vtr_cli.logs.writer as writer
from vtr_cli.errors import OutputExistsError
from vtr_cli.logs.reader import Log
from vtr_cli.logs.writer import LogWriter


def test_the_folder_is_fsynced_after_the_rename(tmp_path, monkeypatch):
    synced = []
    real = writer.fsync_dir

    def record(path):
        synced.append((path, sorted(os.listdir(path))))
        real(path)

    monkeypatch.setattr(writer, "fsync_dir", record)
    with LogWriter(tmp_path / "a.mcap") as w:
        w.image("/cam/image_raw", 1, "cam", np.zeros((4, 4), np.uint8))
    # the folder was synced once the log had its final name (not only the file's data)
    assert (tmp_path, ["a.mcap"]) in synced
    assert [t.count for t in Log(tmp_path / "a.mcap").topics()] == [1]


def test_a_failed_log_into_a_new_folder_leaves_no_folder(tmp_path):
    out = tmp_path / "new" / "deeper" / "run"
    with pytest.raises(RuntimeError), LogWriter(out) as w:  # a folder log: run/run.mcap
        w.image("/cam/image_raw", 1, "cam", np.zeros((4, 4), np.uint8))
        raise RuntimeError("the conversion failed half way")
    assert os.listdir(tmp_path) == []  # so the rerun does not say "exists; pass --force"
    (tmp_path / "kept").mkdir()  # a folder that was there before is kept
    with pytest.raises(RuntimeError), LogWriter(tmp_path / "kept" / "x.mcap"):
        raise RuntimeError("failed")
    assert os.listdir(tmp_path) == ["kept"] and os.listdir(tmp_path / "kept") == []


def test_force_replaces_a_log_folder_whole_and_never_a_folder_of_other_files(tmp_path):
    """Issue 16: ``--out DIR/ --force`` replaces the old log folder (an old file left inside
    would be read as part of the new log), and never deletes a folder that holds other files."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "run_0.mcap").write_bytes(b"an old split of another recording")
    (out / "metadata.yaml").write_text("old")
    with LogWriter(f"{out}{os.sep}", force=True) as w:
        w.image("/cam/image_raw", 1, "cam", np.zeros((4, 4), np.uint8))
    assert sorted(os.listdir(out)) == ["metadata.yaml", "run.mcap"]
    assert sorted(os.listdir(tmp_path)) == ["run"]  # no temp file or folder left beside it
    assert [t.count for t in Log(out).topics()] == [1]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("precious")
    with pytest.raises(OutputExistsError, match="notes.txt"):
        LogWriter(f"{mine}{os.sep}", force=True)
    assert os.listdir(mine) == ["notes.txt"]
