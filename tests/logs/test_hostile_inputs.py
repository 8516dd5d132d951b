"""Crafted logs that once cost gigabytes or megabyte-long error lines (issue 16): each is refused
with a short LogError naming the file, before the memory is spent."""

from __future__ import annotations

import sqlite3
import struct
import zlib

import cv2
import numpy as np
import pytest
import yaml

from tests.helpers.cli import one_line_error, vtr
from tests.helpers.logs import stereo_log
from vtr_cli.errors import LimitError, LogError
from vtr_cli.logs.reader import open_log

# an error line: the path, a sentence and a quoted value of at most MAX_QUOTED_CHARS
MAX_ERROR_CHARS = 600


def _bag_folder(tmp_path, meta: str):
    bag = tmp_path / "bag"
    bag.mkdir()
    stereo_log(bag / "a.mcap", n=1)
    (bag / "metadata.yaml").write_text(meta)
    return bag


def test_yaml_aliases_expanding_past_the_bound_are_refused(tmp_path):
    """A 'billion laughs' metadata.yaml (9 levels of 10 aliases: 10**9 strings) is refused
    before anything is built of it, never expanded (issue 29: aliases within the bound are
    read, tests/robustness/test_hostile_logs.py)."""
    lines = ["x:", "  a0: &a0 [" + ",".join(['"lol"'] * 10) + "]"]
    lines += [f"  a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    lines += ["rosbag2_bagfile_information:", "  storage_identifier: mcap",
              "  relative_file_paths: *a8"]
    bag = _bag_folder(tmp_path, "\n".join(lines) + "\n")
    with pytest.raises(LogError, match="metadata.yaml: more than 1000000 nodes with its "
                       "aliases expanded") as e:
        open_log(bag)
    assert len(str(e.value)) < MAX_ERROR_CHARS


def test_a_metadata_yaml_nested_past_the_parser_is_refused(tmp_path):
    """100,000 nested brackets (100 KB, under the metadata bound) ran PyYAML's recursive
    composer past Python's limit: a RecursionError traceback. Now one line naming the file."""
    bag = _bag_folder(tmp_path, "[" * 100_000)
    with pytest.raises(LogError, match="metadata.yaml: not a rosbag2 metadata.yaml") as e:
        open_log(bag)
    assert len(str(e.value)) < MAX_ERROR_CHARS


def test_a_long_value_in_metadata_is_cut_in_the_error(tmp_path):
    # values 30 KB long, 50 times the error's bound (1 MB ones cost seconds of YAML, both
    # directions, and proved no more)
    doc = {"rosbag2_bagfile_information": {"storage_identifier": "x" * 30_000,
                                           "relative_file_paths": ["a.mcap"]}}
    bag = _bag_folder(tmp_path, yaml.safe_dump(doc))
    with pytest.raises(LogError, match="storage_identifier is 'xxx") as e:
        open_log(bag)
    assert len(str(e.value)) < MAX_ERROR_CHARS
    doc["rosbag2_bagfile_information"] = {"relative_file_paths": [[1] * 10_000]}
    (bag / "metadata.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(LogError, match="relative_file_paths must be a list") as e:
        open_log(bag)
    assert len(str(e.value)) < MAX_ERROR_CHARS


def test_a_5_mb_topic_type_in_a_db3_gives_a_short_error(tmp_path):
    """A sqlite3 bag (rosbag2's schema, written with sqlite3) whose topic type is 5 MB long."""
    db = tmp_path / "t.db3"
    with sqlite3.connect(db) as con:
        con.execute("CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT)")
        con.execute("INSERT INTO schema VALUES (3, 'humble')")
        con.execute("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT "
                    "NOT NULL, serialization_format TEXT NOT NULL, offered_qos_profiles TEXT "
                    "NOT NULL)")
        con.execute("CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
                    "timestamp INTEGER NOT NULL, data BLOB NOT NULL)")
        con.execute("INSERT INTO topics VALUES (1, '/x', ?, 'cdr', '')",
                    ("pkg/msg/" + "T" * 5_000_000,))
        con.execute("INSERT INTO messages VALUES (1, 1, 1000, x'00010000')")
    p = vtr("info", db)
    assert len(p.stderr) < MAX_ERROR_CHARS, p.stderr[:MAX_ERROR_CHARS]
    one_line_error(p, 1, "t.db3")


def test_the_image_cap_counts_decoded_bytes(tmp_path):
    """A 8 KB log of 7000x7000 16-bit RGBA PNGs (49 MP: under the pixel cap, 392 MB decoded)
    is refused before decoding; a 4K mono8 PNG (8.3 MB decoded) is read."""
    from vtr_cli.logs.images import decode_compressed

    ihdr = b"IHDR" + struct.pack(">IIBBBBB", 7000, 7000, 16, 6, 0, 0, 0)
    idat = b"IDAT" + zlib.compress(b"\0" * 100_000, 9)
    png = (b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + ihdr + struct.pack(">I", zlib.crc32(ihdr))
           + struct.pack(">I", len(idat) - 4) + idat + struct.pack(">I", zlib.crc32(idat)))
    with pytest.raises(LimitError, match="392000000 bytes, over vtr's limit of 67108864"):
        decode_compressed("png", png, "x.mcap")
    ok = cv2.imencode(".png", np.zeros((2160, 3840), np.uint8))[1].tobytes()
    assert decode_compressed("png", ok, "x.mcap").shape == (2160, 3840)


def _bz2_bag(path, n_images: int, t0_s: int = 1):
    """A ROS 1 bag (rosbags' writer) of ``n_images`` 4096x4096 zero mono8 images in one bz2
    chunk: a few KB on disk, 16.8 MB an image decompressed."""
    from rosbags.rosbag1 import Writer as Ros1Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    image, hdr, time = (ts.types[n] for n in ("sensor_msgs/msg/Image", "std_msgs/msg/Header",
                                              "builtin_interfaces/msg/Time"))
    w = Ros1Writer(path)
    w.set_compression(Ros1Writer.CompressionFormat.BZ2)
    w.chunk_threshold = 2**31  # one chunk
    w.open()
    c = w.add_connection("/cam/image_raw", "sensor_msgs/msg/Image", typestore=ts)
    data = np.zeros(4096 * 4096, np.uint8)
    for i in range(n_images):
        h = hdr(seq=i, stamp=time(sec=t0_s + i, nanosec=0), frame_id="cam")
        w.write(c, (t0_s + i) * 10**9, ts.serialize_ros1(image(
            header=h, height=4096, width=4096, encoding="mono8", is_bigendian=0, step=4096,
            data=data), "sensor_msgs/msg/Image"))
    w.close()
    return path


def test_a_bz2_chunk_is_bounded_below_the_run_s_memory(tmp_path):
    """15 images in one chunk (252 MB decompressed from ~10 KB) took 1 GB in info: refused."""
    from vtr_cli.logs.bags import MAX_CHUNK_BYTES

    log = open_log(_bz2_bag(tmp_path / "big.bag", 15))
    with pytest.raises(LogError, match=f"more than {MAX_CHUNK_BYTES / 2**20:.3g} MB"):
        list(log.messages(["/cam/image_raw"]))


def _peak_bytes(log) -> tuple[int, int]:
    """(messages read, peak bytes traced) reading a log's images."""
    import tracemalloc

    tracemalloc.start()
    try:
        n = sum(1 for _ in log.messages(["/cam/image_raw"]))
        return n, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_split_parts_are_read_one_after_another(tmp_path):
    """The parts of a split bag, one after the other in time, are read one at a time: the
    peak is one part's, never with another part's chunk (3 images, 50 MB) held beside it."""
    bag = tmp_path / "s"
    bag.mkdir()
    for k in range(3):
        _bz2_bag(bag / f"s_{k}.bag", 3, t0_s=1 + 10 * k)
    _, one = _peak_bytes(open_log(bag / "s_0.bag"))
    n, split = _peak_bytes(open_log(bag))
    assert n == 9
    assert split < one + 3 * 4096 * 4096, (split, one)


def test_a_file_compressed_part_is_bounded_before_it_is_decompressed(tmp_path):
    """A rosbag2 folder compressed by file whose .mcap.zstd is a small MCAP and 80 MiB of zeros
    (a few KB compressed): refused before rosbags writes it out to a temporary file."""
    import zstandard

    from vtr_cli.logs.bags import MIN_FILE_LIMIT_BYTES

    bag = tmp_path / "zb"
    bag.mkdir()
    mcap = stereo_log(tmp_path / "zb_0.mcap", n=1).read_bytes()
    (bag / "zb_0.mcap.zstd").write_bytes(
        zstandard.ZstdCompressor().compress(mcap + bytes(80 * 2**20)))
    (bag / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": {
        "version": 5, "storage_identifier": "mcap", "relative_file_paths": ["zb_0.mcap.zstd"],
        "compression_mode": "FILE", "compression_format": "zstd"}}))
    with pytest.raises(LimitError, match=f"zb_0.mcap.zstd: decompresses to more than "
                                         f"{MIN_FILE_LIMIT_BYTES} bytes"):
        open_log(bag)


def test_a_split_bag_part_listed_twice_or_copied_is_refused(tmp_path):
    """metadata.yaml listing one file twice (also as ./a.mcap), or parts that are copies of one
    another, would read as a log three times as long."""
    import shutil

    bag = _bag_folder(tmp_path, yaml.safe_dump({"rosbag2_bagfile_information": {
        "storage_identifier": "mcap", "relative_file_paths": ["a.mcap", "./a.mcap", "a.mcap"]}}))
    with pytest.raises(LogError, match=r"relative_file_paths\[1\] './a.mcap' is the file of "
                                       r"relative_file_paths\[0\] 'a.mcap' again"):
        open_log(bag)
    for name in ("b.mcap", "c.mcap"):
        shutil.copy(bag / "a.mcap", bag / name)
    (bag / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": {
        "storage_identifier": "mcap", "relative_file_paths": ["a.mcap", "b.mcap", "c.mcap"]}}))
    with pytest.raises(LogError, match="b.mcap: the same messages as .*a.mcap"):
        open_log(bag)
