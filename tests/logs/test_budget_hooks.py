"""The decompression budget's hooks into mcap and rosbags: installed only onto the attributes
they replace as they are (a library version that renamed one would read past the budget
unseen), else reading is refused naming the versions and what is missing."""

from __future__ import annotations

import pytest

from tests.helpers.logs import stereo_log
from vtr_cli.errors import HookError
from vtr_cli.logs import budget
from vtr_cli.logs.reader import open_log


@pytest.fixture
def uninstalled(monkeypatch):
    """As in a fresh process before its first read (the hooks are installed once)."""
    monkeypatch.setattr(budget, "_INSTALLED", False)


def test_the_hooks_find_what_they_replace_in_the_installed_libraries():
    assert budget._problems() == []


def test_a_renamed_mcap_function_refuses_reading(uninstalled, monkeypatch, tmp_path):
    import mcap.stream_reader

    log = stereo_log(tmp_path / "a.mcap", n=2)
    monkeypatch.delattr(mcap.stream_reader, "get_chunk_data_stream")
    with pytest.raises(HookError, match=r"mcap \d.*rosbags \d.*get_chunk_data_stream is missing"):
        open_log(log)
    assert budget._INSTALLED is False


def test_a_changed_signature_refuses_reading(uninstalled, monkeypatch):
    from rosbags.rosbag1 import reader as ros1

    monkeypatch.setattr(ros1, "read_bytes", lambda stream, n: b"")
    before = ros1.Header.read
    with pytest.raises(HookError, match=r"read_bytes takes \(stream, n\), the hook expects "
                                        r"\(src, size\)"):
        budget.install()
    assert ros1.Header.read == before  # nothing replaced when anything is missing


def test_a_missing_decompressor_entry_refuses_reading(uninstalled, monkeypatch):
    from rosbags.rosbag2 import storage_mcap

    monkeypatch.setattr(storage_mcap, "DECOMPRESSORS", {"": lambda x, _: x})
    with pytest.raises(HookError, match=r"DECOMPRESSORS has no 'lz4'"):
        budget.install()
