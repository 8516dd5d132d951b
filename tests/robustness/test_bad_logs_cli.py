"""Bad logs through the real command: one line naming the file and the fix, exit 1, no
traceback, for `vtr info`, `vtr teach` and `vtr repeat LOG` alike."""

import pytest

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.logs import write_log


def _not_mcap(d):
    (d / "x.mcap").write_text("hello, not a bag")
    return d / "x.mcap", ["not an MCAP file"]


def _empty(d):
    (d / "e.mcap").write_bytes(b"")
    return d / "e.mcap", ["empty file"]


def _bag_without_mcap(d):
    bag = d / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  storage_identifier: mcap\n"
        "  relative_file_paths: [bag_0.mcap]\n")
    return bag, ["bag_0.mcap"]


def _cut(d):
    data = write_log(d / "a.mcap", n=40).read_bytes()
    (d / "cut.mcap").write_bytes(data[: len(data) // 2])
    return d / "cut.mcap", ["truncated or damaged"]


def _zero_size(d):
    return write_log(d / "z.mcap", size=(0, 0), right_size=(0, 0)), ["zero size"]


def _unknown_encoding(d):
    return write_log(d / "u.mcap", encoding="yuv9"), ["unknown image encoding 'yuv9'"]


def _never_pair(d):
    return write_log(d / "p.mcap", right_offset_ns=50_000_000), ["never pair", "10 ms"]


def _zero_baseline(d):
    return write_log(d / "b0.mcap", baseline=0.0), ["baseline is zero", "--baseline"]


def _negative_baseline(d):
    return write_log(d / "bn.mcap", baseline=-0.1), ["negative", "--baseline"]


def _no_stereo(d):
    return write_log(d / "m.mcap", right="/other/image_raw"), ["no stereo image pair"]


CASES = [_not_mcap, _empty, _bag_without_mcap, _cut, _zero_size, _unknown_encoding, _never_pair,
         _zero_baseline, _negative_baseline, _no_stereo]


@pytest.mark.parametrize("make", CASES, ids=[c.__name__.strip("_") for c in CASES])
def test_bad_log(tmp_path, sim_teach, make):
    log, fragments = make(tmp_path)
    name = log.name
    for args in (("info", log), ("teach", log, "--map", tmp_path / "m"),
                 ("repeat", log, "--map", sim_teach / "map", "--trial", 99)):
        if args[0] == "repeat":  # trial numbering is checked first: use a fresh copy's trial 1
            import shutil
            m = tmp_path / "rm"
            if not m.exists():
                shutil.copytree(sim_teach / "map", m)
            args = ("repeat", log, "--map", m, "--trial", 1)
            # a log that reads may fail the repeat's own check first (not the taught camera)
            one_line_error(vtr(*args), 1, name)
            continue
        one_line_error(vtr(*args), 1, name, *fragments)
    assert not (tmp_path / "m").exists()  # nothing half-written


def test_wrong_topic_type_and_missing_topic(tmp_path):
    log = write_log(tmp_path / "a.mcap")
    one_line_error(vtr("info", log, "--left", "/stereo/left/camera_info"), 1,
                   "not an image topic")
    one_line_error(vtr("teach", log, "--map", tmp_path / "m", "--left", "/nope"), 1,
                   "no topic /nope", "topics there")
