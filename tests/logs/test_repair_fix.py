"""A damaged log's error suggests a fix the user has: re-recording, or a tool of the log's format
that vtr does not install, named as that tool's with where to get it (issue 28: errors
suggested `mcap recover`, which nothing the set-up installs provides)."""

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.logs import write_log
from vtr_cli.logs.base import REPAIR_FIX


def test_a_truncated_mcap_names_the_mcap_cli_as_a_separate_download(tmp_path):
    data = write_log(tmp_path / "a.mcap", n=40).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    one_line_error(vtr("info", cut), 1, str(cut), "truncated or damaged", "re-record it",
                   "`mcap recover` of the mcap CLI", "separate download")


def test_every_storage_names_its_tool_as_not_vtr_s():
    """Each fix names whose tool it is (ROS 1, sqlite3, the mcap CLI): none reads as a command
    of vtr or of its set-up."""
    owners = {"ros1": "ROS 1's", "sqlite3": "the sqlite3 tool's", "mcap": "the mcap CLI"}
    assert REPAIR_FIX.keys() == owners.keys()
    for storage, fix in REPAIR_FIX.items():
        assert fix.startswith("re-record it") and owners[storage] in fix, (storage, fix)
