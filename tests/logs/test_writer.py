"""The log writer: the rename into place is made durable, and a log never finished leaves
nothing behind (issue 16 item 12)."""

import os

import numpy as np
import pytest

import vtr_cli.logs.writer as writer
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
