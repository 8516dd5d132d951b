"""`vtr convert log`: an output that is the input (the file itself, a link to it, or the folder
of a split bag's parts) is refused before anything is written, naming both, even with --force."""

import json
import os

import pytest

from tests.helpers.bags import write_rosbag2
from tests.helpers.cli import one_line_error, vtr
from tests.helpers.logs import corrupt_log
from vtr_cli.logs.writer import LogWriter


@pytest.fixture
def small_mcap(tmp_path):
    """A few poses written by vtr's own writer (what convert copies does not matter here)."""
    path = tmp_path / "in.mcap"
    with LogWriter(path) as out:
        for i in range(5):
            out.pose("/ground_truth/pose", 1_000_000_000 + i * 100_000_000, "world",
                     (0.1 * i, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    return path


def _unchanged(paths):
    return {p: (p.stat().st_ino, p.stat().st_size, p.stat().st_mtime_ns) for p in paths}


def test_convert_log_refuses_to_write_over_its_input(small_mcap, tmp_path):
    before = _unchanged([small_mcap])
    one_line_error(vtr("convert", "log", small_mcap, "--out", small_mcap, "--force"), 1,
                   str(small_mcap), "is the input")
    link = tmp_path / "link.mcap"
    os.symlink(small_mcap, link)  # another name of the same file
    one_line_error(vtr("convert", "log", small_mcap, "--out", link, "--force"), 1, str(link),
                   str(small_mcap))
    one_line_error(vtr("convert", "log", link, "--out", small_mcap, "--force"), 1)
    assert _unchanged([small_mcap]) == before and link.is_symlink()


def test_convert_log_refuses_the_folder_or_a_part_of_a_split_input(small_mcap, tmp_path):
    bag = write_rosbag2(small_mcap, tmp_path / "split", "mcap", parts=2)
    parts = sorted(bag.glob("*.mcap"))
    assert len(parts) == 2
    before = _unchanged([bag / "metadata.yaml", *parts])
    # --out DIR/ replaces the folder whole (its parts with it); --out PART writes over a part
    one_line_error(vtr("convert", "log", bag, "--out", f"{bag}{os.sep}", "--force"), 1,
                   str(bag), "input")
    one_line_error(vtr("convert", "log", bag, "--out", parts[1], "--force"), 1, str(parts[1]),
                   "input")
    assert _unchanged([bag / "metadata.yaml", *parts]) == before
    # a new file beside it is fine
    p = vtr("convert", "log", bag, "--out", tmp_path / "one.mcap")
    assert p.returncode == 0, p.stderr


def test_convert_log_refuses_the_metadata_of_a_rosbag2_input(small_mcap, tmp_path):
    """Review 2: ``--out BAG/metadata.yaml --force`` replaced the input bag's metadata.yaml by
    the MCAP written (it is no part file, nor a folder holding one), leaving the bag
    unreadable; it is the input's as much as its parts are."""
    bag = write_rosbag2(small_mcap, tmp_path / "split", "mcap", parts=2)
    before = _unchanged([bag / "metadata.yaml"])
    one_line_error(vtr("convert", "log", bag, "--out", bag / "metadata.yaml", "--force"), 1,
                   "metadata.yaml", "input")
    assert _unchanged([bag / "metadata.yaml"]) == before


def test_convert_log_refuses_another_name_of_its_input_file(small_mcap, tmp_path):
    """Review 2: the input was told from ``--out`` by their real paths, which differ for one
    file under two names that are no links: a hard link here, and as much ``IN.MCAP`` for
    ``in.mcap`` on a case-insensitive file system or a bind mount's other path. The file's
    identity (device, inode) tells them apart."""
    other = tmp_path / "other-name.mcap"
    os.link(small_mcap, other)
    one_line_error(vtr("convert", "log", small_mcap, "--out", other, "--force"), 1,
                   str(other), "is the input")
    assert os.path.samefile(small_mcap, other)


def test_corrupt_messages_are_left_out_and_the_conversion_finishes_degraded(tmp_path):
    """What `convert log --help` promises: a corrupt message left out, counted, exit 3; with
    --strict a one-line error and no output."""
    src = corrupt_log(tmp_path / "c.mcap")  # 2 of its 12 images corrupt
    p = vtr("convert", "log", src, "--out", tmp_path / "out.mcap", "--json")
    assert p.returncode == 3, p.stderr
    assert json.loads(p.stdout)["skipped_messages"] == 2
    assert "2 corrupt messages skipped" in p.stderr
    one_line_error(vtr("convert", "log", src, "--out", tmp_path / "s.mcap", "--strict"), 1,
                   str(src), "--strict")
    assert not (tmp_path / "s.mcap").exists()
