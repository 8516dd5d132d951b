"""ROS 1 bags, rosbag2 sqlite3 and split bags, written by rosbags from the real KITTI and EuRoC
images: the same pairs, calibration and taught map as the MCAP log (issue 13), and a one-line
error naming the file for each kind of bad bag (issues 13 and 16)."""

import contextlib
import io
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.bags import FORMATS, write_format, write_ros1_parts, write_rosbag2
from tests.helpers.cli import one_line_error, vtr
from tests.helpers.paths import shared
from vtr_cli.commands.convert import ConvertConfig, convert
from vtr_cli.commands.info import InfoConfig, info
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.errors import VtrError
from vtr_cli.logs.bags import SplitLog
from vtr_cli.logs.reader import open_log
from vtr_cli.logs.stereo import StereoOptions, StereoStream, choose_stereo
from vtr_cli.store.mapstore import load_map

KITTI_FRAMES = 12  # consecutive: 13 m of driving, one vertex a frame (1.2 m apart)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """The first KITTI frames and the EuRoC static pairs as MCAP (vtr convert), and the same
    logs in every other format, by rosbags' writers: {dataset: {format: path}}."""
    d = tmp_path_factory.mktemp("bags")
    kitti = d / "kitti-src"
    src = shared("kitti-straight")
    for sub in ("image_l", "image_r"):
        (kitti / sub).mkdir(parents=True)
        for f in sorted((src / sub).iterdir())[:KITTI_FRAMES]:
            shutil.copy(f, kitti / sub / f.name)
    shutil.copy(src / "calib.txt", kitti / "calib.txt")
    # ground truth too, so that a repeat on these logs reads /ground_truth/pose in a pass of its own
    poses = (src / "poses.txt").read_text().splitlines()[:KITTI_FRAMES]
    (kitti / "poses.txt").write_text("\n".join(poses) + "\n")
    out = {}
    for name, kind, folder in (("kitti", "kitti", kitti), ("euroc", "euroc",
                                                            shared("euroc-static"))):
        mcap = Path(convert(ConvertConfig(kind, folder, d / f"{name}.mcap")).log)
        (d / name).mkdir()
        out[name] = {fmt: write_format(mcap, fmt, d / name) for fmt in FORMATS}
    return out


def _info(path):
    """What ``vtr info --json`` prints (the command itself is run on the T265 bag below)."""
    res = info(InfoConfig(path))
    assert res.missing_for_teach is None
    return json.loads(json.dumps(res.to_dict()))


@pytest.mark.parametrize("dataset", ["kitti", "euroc"])
def test_every_format_gives_the_same_info(logs, dataset):
    ref = _info(logs[dataset]["mcap"])
    assert ref["stereo"]["pairs"] == (KITTI_FRAMES if dataset == "kitti" else 30)
    for fmt, path in logs[dataset].items():
        got = _info(path)
        assert got["stereo"] == ref["stereo"], fmt
        assert got["topics"] == ref["topics"], fmt
        assert (got["start_ns"], got["end_ns"], got["messages"]) == \
            (ref["start_ns"], ref["end_ns"], ref["messages"]), fmt
        assert got["storage"] == {"m": "mcap", "r": "ros1", "d": "sqlite3"}[
            fmt.removeprefix("split-")[0]], fmt
        assert len(got["files"]) == (3 if fmt.startswith("split") else 1), fmt


def test_euroc_rectified_frames_identical_in_every_format(logs):
    """Raw EuRoC pairs rectified from CameraInfo's K, D, R, P: a ROS 1 CameraInfo (D K R P) must
    give the very same calibration and pixels as the ROS 2 one."""
    ref = None
    for fmt, path in logs["euroc"].items():
        if fmt in ("ros1-bz2", "split-mcap"):  # read as ros1 and mcap are: only slower
            continue
        log = open_log(path)
        topics, cal = choose_stereo(log, StereoOptions())
        assert cal.needs_rectification, fmt
        frames = list(StereoStream(log, topics, cal))
        if ref is None:
            ref = frames
            continue
        assert [f.stamp_ns for f in frames] == [f.stamp_ns for f in ref], fmt
        for a, b in zip(frames, ref, strict=True):
            np.testing.assert_array_equal(a.left, b.left, err_msg=fmt)
            np.testing.assert_array_equal(a.right, b.right, err_msg=fmt)


def test_db3_without_message_definitions_reads_with_humble_types(logs, tmp_path):
    """ROS 2 Humble's sqlite3 bags carry no message definitions (schema 3): read with the ROS 2
    Humble types, the same calibration and pixels as the MCAP log."""
    import sqlite3

    bag = tmp_path / "humble"
    shutil.copytree(logs["euroc"]["db3"], bag)
    with sqlite3.connect(next(bag.glob("*.db3"))) as con:
        con.execute("DELETE FROM message_definitions")
        con.execute("UPDATE schema SET schema_version = 3")
    # the bag carries no definitions: its types are ROS 2 Humble's
    humble = open_log(bag)
    assert {c.msgdef.format.name for c in humble._reader.connections} == {"NONE"}
    frames = {}
    for name, path in (("humble", bag), ("mcap", logs["euroc"]["mcap"])):
        log = open_log(path)
        topics, cal = choose_stereo(log, StereoOptions())
        frames[name] = (cal.to_dict(), list(StereoStream(log, topics, cal)))
    assert frames["humble"][0] == frames["mcap"][0]
    assert len(frames["humble"][1]) == 30
    for a, b in zip(frames["humble"][1], frames["mcap"][1], strict=True):
        np.testing.assert_array_equal(a.left, b.left)


def test_every_format_teaches_the_same_map_and_repeats_the_same_trial(logs, tmp_path):
    poses = {}
    for fmt in ("mcap", "ros1-lz4", "split-ros1", "db3", "split-db3", "split-mcap"):
        res = teach(TeachConfig(map_dir=tmp_path / fmt, log=logs["kitti"][fmt]))
        assert res.vertices == KITTI_FRAMES, fmt
        v = load_map(tmp_path / fmt).vertices
        poses[fmt] = np.array([v.T_map_vertex(i) for i in range(len(v))])
    for fmt, p in poses.items():
        np.testing.assert_allclose(p, poses["mcap"], rtol=0, atol=1e-9, err_msg=fmt)
    # and a repeat on the same pairs, read from another format, gives the same trial
    trials = {}
    for fmt in ("mcap", "split-db3", "ros1-bz2", "db3-zstd-file"):
        shutil.copytree(tmp_path / "mcap", tmp_path / f"r-{fmt}", ignore=shutil.ignore_patterns(
            "trials", ".lock"))
        # a copy: what this process read of the fixture's file before is kept for later passes
        path = tmp_path / f"log-{fmt}" / logs["kitti"][fmt].name
        path.parent.mkdir()
        (shutil.copytree if logs["kitti"][fmt].is_dir() else shutil.copy)(logs["kitti"][fmt],
                                                                           path)
        with counting_decompressions() as count:
            res = repeat(RepeatConfig(map_dir=tmp_path / f"r-{fmt}", trial=1, log=path))
        trials[fmt] = {k: v for k, v in res.to_dict().items()
                       if k not in ("trial_dir", "wall_time_s", "frames_per_s")}
        # a repeat reads its log in several passes (pairs, ground truth, ...); a compressed
        # log is decompressed once all the same (review, stop 19: ~3 times for bz2, twice
        # for zstd by file): each ROS 1 chunk, each zstd file once
        assert count == {"bz2": ros1_chunks(path) if fmt == "ros1-bz2" else 0,
                         "zstd": len(list(path.glob("*.zstd"))) if "zstd" in fmt else 0}, fmt
    assert trials["split-db3"]["steps"] == KITTI_FRAMES
    assert math.isfinite(trials["mcap"]["true_max_lateral_error_m"])  # the truth pass is read
    for fmt in ("split-db3", "ros1-bz2", "db3-zstd-file"):
        assert json.dumps(trials[fmt]) == json.dumps(trials["mcap"]), fmt  # NaN-safe equality


def ros1_chunks(bag):
    """The chunks of a ROS 1 bag (rosbags' own index of it)."""
    from rosbags.rosbag1 import Reader

    with Reader(bag) as r:
        return len(r.chunks)


@contextlib.contextmanager
def counting_decompressions():
    """Counts, while in the block, the bz2 chunks and zstd files decompressed (by vtr or by
    rosbags): {"bz2": n, "zstd": n}."""
    import bz2

    import zstandard
    from rosbags.rosbag2 import reader as ros2_reader

    count = {"bz2": 0, "zstd": 0}
    real_bz2, real_zstd, real_open = (bz2.BZ2Decompressor, zstandard.ZstdDecompressor,
                                      ros2_reader.zstd.open)

    def counted(kind, make):
        def new(*args, **kwargs):
            count[kind] += 1
            return make(*args, **kwargs)
        return new

    class Zstd:  # a file is decompressed as a stream (chunks from memory: not counted)
        def __init__(self, *args, **kwargs):
            self._real = real_zstd(*args, **kwargs)

        def __getattr__(self, name):
            real = getattr(self._real, name)
            if name not in ("stream_reader", "copy_stream", "read_to_iter"):
                return real

            def from_file(source, *args, **kwargs):
                count["zstd"] += not isinstance(source, io.BytesIO)
                return real(source, *args, **kwargs)
            return from_file

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(bz2, "BZ2Decompressor", counted("bz2", real_bz2))
        mp.setattr(zstandard, "ZstdDecompressor", Zstd)
        mp.setattr(ros2_reader.zstd, "open", counted("zstd", real_open))
        yield count


def test_split_bag_reads_every_file_in_log_time_order(logs):
    """The three files cut the log wherever the message count says: every message of every file
    comes out once, in log-time order, each counted in the topic list."""
    log = open_log(logs["kitti"]["split-db3"])
    per_file = [len(list(p.messages([t.name for t in p.topics()]))) for p in log.parts]
    assert min(per_file) > 0
    stamps = [m.log_time_ns for m in log.messages([t.name for t in log.topics()])]
    assert stamps == sorted(stamps)
    # two images, two CameraInfo and a ground-truth pose a frame, one /tf_static
    assert len(stamps) == sum(per_file) == sum(t.count for t in log.topics())
    assert len(stamps) == 5 * KITTI_FRAMES + 1


def test_t265_is_listed_and_teach_asks_for_a_calibration(tmp_path):
    """A real recording without CameraInfo (issue 17 item 5): info lists its topics like
    ``ros2 bag info``, then says what teach misses."""
    p = vtr("info", shared("t265-ros2"), "--json")
    one_line_error(p, 1, "no CameraInfo", "--calib")
    res = json.loads(p.stdout)
    counts = {t["topic"]: (t["type"], t["count"]) for t in res["topics"]}
    assert counts["/camera/fisheye1/image_raw"] == ("sensor_msgs/msg/Image", 3)
    assert counts["/camera/odom/sample"] == ("nav_msgs/msg/Odometry", 19)
    assert res["stereo"] is None and "--calib" in res["missing_for_teach"]
    assert res["storage"] == "mcap" and res["size_bytes"] > 0
    assert res["end_ns"] - res["start_ns"] == round(res["duration_s"] * 1e9)
    p = vtr("info", shared("t265-ros2"))
    assert "/camera/gyro/sample" in p.stdout and "sensor_msgs/msg/Imu" in p.stdout
    one_line_error(vtr("teach", shared("t265-ros2"), "--map", tmp_path / "m"), 1,
                   "no CameraInfo", "--calib")
    assert not (tmp_path / "m").exists()


# --- bad bags: one line naming the file, exit 1, nothing written ------------------------------

def _cut(path, d):
    data = path.read_bytes()
    cut = d / f"cut{path.suffix}"
    cut.write_bytes(data[: len(data) // 2])
    return cut


def _bad_ros1_cut(logs, d):
    return _cut(logs["kitti"]["ros1"], d), ["cut.bag", "ROS 1 bag", "rosbag reindex"]


def _bad_db3_cut(logs, d):
    return _cut(next(logs["kitti"]["db3"].glob("*.db3")), d), ["cut.db3"]


def _bad_ros1_not_a_bag(logs, d):
    (d / "x.bag").write_text("#ROSBAG V1.2\nnot really")
    return d / "x.bag", ["x.bag", "not an MCAP file, ROS 1 bag or rosbag2 sqlite3"]


def _bad_db3_wrong_type(logs, d):
    bag = d / "b"
    shutil.copytree(logs["kitti"]["db3"], bag)
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("storage_identifier: sqlite3",
                                             "storage_identifier: mcap"))
    return bag, ["b/db3_0.db3", "not an MCAP file", "(it is a rosbag2 sqlite3 file)"]


def _bad_split_without_metadata(logs, d):
    bag = d / "s"
    shutil.copytree(logs["kitti"]["split-db3"], bag)
    (bag / "metadata.yaml").unlink()
    return bag, ["s: 3 log files and no metadata.yaml"]


def _bad_split_missing_part(logs, d):
    bag = d / "s"
    shutil.copytree(logs["kitti"]["split-db3"], bag)
    (bag / "split-db3_1.db3").unlink()
    return bag, ["s: split bag part split-db3_1.db3 (2 of 3)", "missing"]


def _bad_split_part_of_another_bag(logs, d):  # a topic of another type in one file
    import sqlite3

    bag = d / "t"
    shutil.copytree(logs["kitti"]["split-db3"], bag)
    with sqlite3.connect(bag / "split-db3_1.db3") as con:
        con.execute("UPDATE topics SET type = 'std_msgs/msg/String' WHERE name = '/tf_static'")
    return bag, ["t/split-db3_1.db3: /tf_static is std_msgs/msg/String", "not one split bag"]


def _bad_ros1_split_missing_part(logs, d):
    bag = d / "r"
    shutil.copytree(logs["kitti"]["split-ros1"], bag)
    (bag / "split-ros1_1.bag").unlink()
    return bag, ["r: ROS 1 split bag part split-ros1_1.bag is missing"]


def _bad_unrelated_logs(logs, d):  # issue 17 item 8: not called a split bag
    bag = d / "u"
    bag.mkdir()
    shutil.copy(logs["kitti"]["mcap"], bag / "a.mcap")
    shutil.copy(logs["euroc"]["ros1"], bag / "b.bag")
    return bag, ["u: 2 log files and no metadata.yaml", "give one file"]


def _bad_compressed_counts(logs, d):  # counts come from metadata.yaml: validated on read
    bag = d / "z"
    shutil.copytree(logs["kitti"]["db3-zstd-file"], bag)
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace(f"message_count: {KITTI_FRAMES}\n",
                                             "message_count: lots\n"))
    return bag, ["z: not a readable zstd-compressed rosbag2 sqlite3 bag"]


def _meta(d, text, files=()):
    bag = d / "m"
    bag.mkdir()
    for f in files:
        shutil.copy(f, bag / f.name)
    (bag / "metadata.yaml").write_text(text)
    return bag


def _bad_metadata_number_path(logs, d):  # issue 16 item 2
    return _meta(d, "rosbag2_bagfile_information:\n  storage_identifier: mcap\n"
                    "  relative_file_paths: [5]\n"), ["metadata.yaml", "list of file names"]


def _bad_metadata_absolute_path(logs, d):  # issue 16 item 7: a real log, outside the folder
    target = logs["kitti"]["mcap"]
    return _meta(d, "rosbag2_bagfile_information:\n  storage_identifier: mcap\n"
                    f"  relative_file_paths: [{target}]\n"), ["metadata.yaml", "leaves the bag"]


def _bad_metadata_parent_path(logs, d):
    return _meta(d, "rosbag2_bagfile_information:\n  storage_identifier: mcap\n"
                    "  relative_file_paths: [../kitti.mcap]\n"), ["metadata.yaml", "leaves the bag"]


def _bad_metadata_link_out(logs, d):
    bag = _meta(d, "rosbag2_bagfile_information:\n  storage_identifier: mcap\n"
                   "  relative_file_paths: [x.mcap]\n")
    (bag / "x.mcap").symlink_to(logs["kitti"]["mcap"])
    return bag, ["metadata.yaml", "link out of the bag folder"]


def _bad_metadata_not_yaml(logs, d):
    return _meta(d, "rosbag2_bagfile_information: [unclosed\n"), ["metadata.yaml", "not a rosbag2"]


def _bad_metadata_storage(logs, d):
    return _meta(d, "rosbag2_bagfile_information:\n  storage_identifier: rosbag_v2\n"
                    "  relative_file_paths: [a.bag]\n"), ["metadata.yaml", "'rosbag_v2'"]


def _bad_metadata_compression(logs, d):
    return _meta(d, "rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n"
                    "  compression_format: lz4\n  compression_mode: file\n"
                    "  relative_file_paths: [a.db3]\n"), ["metadata.yaml", "'lz4'", "zstd"]


BAD = [_bad_ros1_cut, _bad_db3_cut, _bad_ros1_not_a_bag, _bad_db3_wrong_type,
       _bad_split_without_metadata, _bad_split_missing_part, _bad_split_part_of_another_bag,
       _bad_ros1_split_missing_part,
       _bad_unrelated_logs, _bad_compressed_counts, _bad_metadata_number_path,
       _bad_metadata_absolute_path, _bad_metadata_parent_path, _bad_metadata_link_out,
       _bad_metadata_not_yaml, _bad_metadata_storage, _bad_metadata_compression]


@pytest.mark.parametrize("make", BAD, ids=[c.__name__.removeprefix("_bad_") for c in BAD])
def test_bad_bag_one_line_naming_the_file(logs, tmp_path, make):
    log, fragments = make(logs, tmp_path)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    one_line_error(vtr("info", log), 1, *fragments)
    with pytest.raises(VtrError) as err:  # teach through its function (the CLI: the same line)
        teach(TeachConfig(map_dir=tmp_path / "map", log=log))
    assert "\n" not in str(err.value) and all(f in str(err.value) for f in fragments)
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_corrupt_message_in_a_bag_is_skipped_or_stops_a_strict_read(logs, tmp_path):
    """One image whose payload is cut short: counted and left out, or with --strict an error."""
    bag = write_rosbag2(logs["kitti"]["mcap"], tmp_path / "c")
    import sqlite3

    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        (topic_id,) = con.execute("SELECT id FROM topics WHERE name = ?",
                                  ("/stereo/right/image_rect",)).fetchone()
        con.execute("UPDATE messages SET data = substr(data, 1, 40) WHERE id = (SELECT min(id) "
                    "FROM messages WHERE topic_id = ?)", (topic_id,))
    p = vtr("info", bag, "--json")
    assert p.returncode == 3, p.stderr  # finished, degraded
    res = json.loads(p.stdout)["stereo"]
    assert (res["skipped_messages"], res["pairs"], res["unpaired_left"]) == (1, 11, 1)
    one_line_error(vtr("info", bag, "--strict"), 1, "c_0.db3", "/stereo/right/image_rect",
                   "is corrupt")


def test_convert_log_to_mcap_keeps_every_message(logs, tmp_path):
    """`vtr convert log`: a ROS 1 bag and a split db3 bag as one MCAP, read back with the
    mcap-ros2-support decoder (not vtr's reader): every message, with the original's fields."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    def fields(path):
        out = []
        with open(path, "rb") as f:
            decoded = list(make_reader(f, decoder_factories=[DecoderFactory()])
                           .iter_decoded_messages())
        for _, channel, message, r in decoded:
            key = (channel.topic, message.log_time)
            if hasattr(r, "k"):
                out.append((*key, tuple(r.k), tuple(r.d), tuple(r.p), r.distortion_model))
            elif hasattr(r, "data"):
                out.append((*key, r.header.stamp.sec, r.header.stamp.nanosec, r.encoding,
                            bytes(r.data)))
            else:
                out.append((*key, str(r)))
        return sorted(out)

    ref = fields(logs["euroc"]["mcap"])
    for fmt in ("ros1", "split-db3"):
        out = tmp_path / f"{fmt}.mcap"
        p = vtr("convert", "log", logs["euroc"][fmt], "--out", out, "--json")
        assert p.returncode == 0, p.stderr
        res = json.loads(p.stdout)
        assert res["messages"] == len(ref) and res["left_out_topics"] == []
        assert fields(out) == ref, fmt
    cut = _cut(logs["kitti"]["ros1"], tmp_path)
    one_line_error(vtr("convert", "log", cut, "--out", tmp_path / "x.mcap"), 1, "cut.bag")
    assert not (tmp_path / "x.mcap").exists()


def test_the_guide_lists_the_fields_info_prints(logs):
    """The logs guide's list of `vtr info --json` fields is what info prints, in its order."""
    import re

    from tests.helpers.paths import REPO

    readme = REPO.joinpath("docs", "guide", "logs.md").read_text()
    block = re.search(r"`--json` fields: (.*?)\.\n", readme[readme.index("`vtr info LOG`"):],
                      re.S).group(1)
    top = re.sub(r"\([^)]*\)", "", block)
    res = _info(logs["kitti"]["mcap"])
    assert re.findall(r"`(\w+)`", top) == list(res)
    topic_fields = re.search(r"`topics` \(([^)]*)\)", block).group(1)
    assert re.findall(r"`(\w+)`", topic_fields) == list(res["topics"][0])


@pytest.mark.parametrize("fmt", ["ros1-bz2", "ros1-lz4"])
def test_a_chunk_is_decompressed_only_up_to_the_limit(logs, monkeypatch, fmt):
    """Issue 16's memory bound for ROS 1 bags: a chunk that would decompress past the limit
    (here lowered below one KITTI image, 453 KB) stops the read with the limit in the error."""
    from vtr_cli.errors import LogError
    from vtr_cli.logs import bags

    monkeypatch.setattr(bags.budget, "MAX_CHUNK_BYTES", 200_000)
    log = open_log(logs["kitti"][fmt])
    with pytest.raises(LogError, match=r"ros1-\w+\.bag: .*more than 0.191 MB"):
        list(log.messages(["/stereo/left/image_rect"]))
    monkeypatch.setattr(bags.budget, "MAX_CHUNK_BYTES", 512 * 2**20)
    assert len(list(open_log(logs["kitti"][fmt]).messages(["/stereo/left/image_rect"]))) == \
        KITTI_FRAMES


def test_oversized_message_in_a_bag_is_refused_before_decoding(logs, tmp_path):
    """Issue 16 item 1 holds for every format: a CameraInfo padded past the 64 KiB that the
    largest distortion model needs is refused by its size, as in an MCAP log, not decoded."""
    bag = write_rosbag2(logs["kitti"]["mcap"], tmp_path / "c")
    import sqlite3

    db = next(bag.glob("*.db3"))
    with sqlite3.connect(db) as con:
        (topic_id,) = con.execute("SELECT id FROM topics WHERE name LIKE '%camera_info'"
                                  ).fetchone()
        (mid, data) = con.execute("SELECT id, data FROM messages WHERE topic_id = ? ORDER BY "
                                  "id LIMIT 1", (topic_id,)).fetchone()
        con.execute("UPDATE messages SET data = ? WHERE id = ?",
                    (bytes(data) + bytes(200_000), mid))
    one_line_error(vtr("info", bag), 1, "c_0.db3", "camera_info", "exceed vtr's limit")


def test_split_parts_overlapping_at_their_boundaries_hold_two_chunks_at_most(tmp_path):
    """Issue 16's bound for split parts (review finding): overlapping parts were merged all at
    once, each holding a decompressed chunk (up to 96 MB). Parts that overlap where one hands
    over to the next are opened only when the merge reaches them and dropped when done: at most
    two chunks are held, every message comes out once, in log-time order."""
    from vtr_cli.logs.bags import MAX_OPEN_PARTS

    bag = write_ros1_parts(tmp_path / "s", [(0, 10), (9, 20), (19, 30), (29, 40)])
    log = open_log(bag)
    held, stamps = [], []
    for msg in log.messages(["/chatter"]):
        stamps.append(msg.log_time_ns)
        held.append(sum(sub.current_chunk[0] != -1 for p in log.parts
                        for sub in p._reader.readers))
    assert stamps == sorted(stamps) and len(stamps) == 4 * 40 + 6
    assert max(held) == MAX_OPEN_PARTS == 2  # two at each hand-over, one in between
    assert held.count(1) > held.count(2)


def test_split_parts_overlapping_three_at_once_are_refused(tmp_path):
    """Three parts over the same span are no split bag's (each part follows the last): refused
    when opened, naming the parts, before any chunk is read."""
    bag = write_ros1_parts(tmp_path / "o", [(0, 10), (1, 11), (2, 12)])
    one_line_error(vtr("info", bag), 1, "o_0.bag, o_1.bag and o_2.bag overlap in log time",
                   "at most 2")
    # time ranges that lie (crafted indexes): the merge itself still holds two parts at most
    from vtr_cli.errors import LimitError

    parts = [open_log(f) for f in sorted(bag.glob("*.bag"))]
    for k, p in enumerate(parts):
        p.time_range_ns = lambda k=k: (k * 10**9, k * 10**9 + 1)
    log = SplitLog(bag, "ros1", parts)
    with pytest.raises(LimitError, match="o_0.bag, o_1.bag and o_2.bag overlap"):
        list(log.messages(["/chatter"]))
    # a topic no part holds: nothing, from a split bag as from one file
    assert list(open_log(write_ros1_parts(tmp_path / "n", [(0, 1), (2, 3)])).messages(["/x"])) == []


def _zstd_folder(d: Path, sizes: list[int]) -> tuple[Path, tuple[Path, ...]]:
    """A rosbag2 folder compressed by file: metadata.yaml and one zstd file of zeros (of each
    size, decompressed) per part, a few hundred bytes each on disk."""
    import yaml
    import zstandard

    d.mkdir()
    files = []
    for i, n in enumerate(sizes):
        files.append(d / f"b_{i}.db3.zstd")
        files[-1].write_bytes(zstandard.ZstdCompressor().compress(bytes(n)))
    (d / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": {
        "storage_identifier": "sqlite3", "compression_mode": "file",
        "compression_format": "zstd", "relative_file_paths": [f.name for f in files]}}))
    return d / "metadata.yaml", tuple(files)


def test_a_folder_compressed_by_file_is_bounded_as_a_whole(tmp_path, monkeypatch):
    """Review 2: each file of a zstd-by-file rosbag2 folder was bounded alone (100 times its
    size, at least MIN_FILE_LIMIT_BYTES, 64 MiB), and all are decompressed to the temp folder
    at once, so a folder of many tiny parts took 64 MiB of temp space each (a 100 KB folder of
    400 parts: 25 GiB). The parts together are bounded as one file of their total size; and a
    temp disk that fills is one line naming the file and where (not a bare ENOSPC)."""
    from vtr_cli.errors import LimitError, LogError
    from vtr_cli.logs import bags

    limit = 2**20  # the minimum, made small: three parts of 0.9 MiB pass it one by one
    monkeypatch.setattr(bags.budget, "MIN_FILE_LIMIT_BYTES", limit)
    meta, files = _zstd_folder(tmp_path / "many", [900_000] * 3)
    assert all(limit > 100 * f.stat().st_size for f in files)
    scratch = bags._Scratch()
    with pytest.raises(LimitError, match="many"):
        scratch.folder(meta, files)
    assert not list(scratch._dir.iterdir())  # nothing of it is left in the temp folder
    with pytest.raises(LogError, match=r"b_0.db3.zstd.*/dev/full.*TMPDIR"):
        bags.check_file_compressed(files[0], Path("/dev/full"))


def test_a_temp_folder_that_cannot_hold_the_spill_file_only_costs_time(monkeypatch):
    """Review 2: the spill file of decompressed ROS 1 chunks was made outside the guard that
    lets a full disk fall back to decompressing again, so a temp folder where no file can be
    made (read-only, out of inodes) stopped the read with an OSError; now nothing is kept."""
    import tempfile

    from vtr_cli.logs import bags

    def refuse(*args, **kwargs):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    scratch = bags._Scratch()
    key = ((1, 2, 3000, 4), 17)
    scratch.keep_chunk(key, b"x" * 100)
    assert scratch.chunk(key) is None


def test_what_a_small_file_keeps_is_bounded_by_its_own_size():
    """Review 2: each ROS 1 file kept up to MIN_FILE_LIMIT_BYTES (64 MiB) of its chunks
    decompressed however small it was, so a split bag of many tiny parts could fill the temp
    folder (a tmpfs: memory) up to the last GiB. What is kept is an optimisation: up to
    MAX_FILE_RATIO times the file's size, far more than sensor logs shrink by; beyond it a
    pass decompresses again."""
    from vtr_cli.logs import bags

    scratch = bags._Scratch()
    small, large = ((1, 2, 1000, 4), 17), ((1, 3, 10**6, 4), 17)
    data = b"\0" * (bags.MAX_FILE_RATIO * 1000 + 1)
    scratch.keep_chunk(small, data)
    scratch.keep_chunk(large, data)
    assert scratch.chunk(small) is None and scratch.chunk(large) == data
    scratch.clear()


def test_a_ros1_bag_of_more_connections_than_the_limit_is_refused_before_parsing(
        tmp_path, monkeypatch):
    """The bag header's connection count is checked before rosbags reads and parses every
    connection's definition (the limit lowered: a real over-limit bag takes 4,097 topics)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    from vtr_cli.errors import LimitError
    from vtr_cli.logs import budget

    ts = get_typestore(Stores.ROS1_NOETIC)
    name = "std_msgs/msg/String"
    with Writer(tmp_path / "many.bag") as w:
        for k in range(12):
            c = w.add_connection(f"/t{k}", name, typestore=ts)
            w.write(c, 10**9 + k, ts.serialize_ros1(ts.types[name](data="x"), name))
    monkeypatch.setattr(budget, "MAX_ROS1_CONNECTIONS", 11)
    with pytest.raises(LimitError, match=r"many\.bag: its header lists 12 connections, more "
                                         r"than vtr's limit of 11"):
        open_log(tmp_path / "many.bag")
    monkeypatch.setattr(budget, "MAX_ROS1_CONNECTIONS", 12)
    assert len(open_log(tmp_path / "many.bag").topics()) == 12
