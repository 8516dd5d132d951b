"""The hostile corpus of the log readers (issue 29): crafted logs built with the reference writers
(``mcap``, ``mcap-ros2-support``, ``rosbags``; sqlite3 for what a killed recorder leaves), each run
as a vtr command line by the hostile runner (its peak memory measured in the case's own
process).

Every case must end with an exit code the case allows (0 when the log is legal and must be read,
1 when it must be refused, 3 when messages were dropped), at most one line on stderr besides
progress (the error or the degraded warning, which must say what the case names), no traceback,
a peak under 300 MB (issue 29, as issue 16), within 60 s, and nothing changed under the corpus
folder but the case's own output.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import lz4.frame
import numpy as np
import pytest
import yaml
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Schema
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_typestore

from tests.helpers.bags import write_ros1_parts
from tests.helpers.hostile import PEAK_LIMIT_MB
from tests.helpers.logs import mcap_chunk_listed, stereo_log
from tests.helpers.marks import FULL
from tests.robustness.hostile_runner import record_results
from vtr_cli.logs.messages import TF_MESSAGE

TIME_LIMIT_S = 60.0  # issue 29: every case ends within a minute
BOMB_BYTES = 1_600_000_000  # issue 29: a 49 KB MCAP chunk reached 1.6 GB
STRING = "std_msgs/msg/String"
ROS2 = get_typestore(Stores.ROS2_HUMBLE)
ROS1 = get_typestore(Stores.ROS1_NOETIC)


def _stream(compressor, n: int) -> bytes:
    """``n`` zero bytes through a streaming compressor (never all in memory)."""
    out, block = [], bytes(16 * 2**20)
    for _ in range(n // len(block)):
        out.append(compressor.compress(block))
    out.append(compressor.compress(bytes(n % len(block))))
    out.append(compressor.flush())
    return b"".join(out)


def mcap_chunk_bomb(path: Path, codec: str) -> Path:
    """An unindexed MCAP whose one chunk (a String channel and message, then zeros: records of
    an unknown opcode that readers skip) decompresses to :data:`BOMB_BYTES`."""
    inner = RecordBuilder()
    Schema(id=1, name=STRING, encoding="ros2msg", data=b"string data\n").write(inner)
    Channel(id=1, topic="/chatter", message_encoding="cdr", schema_id=1, metadata={}).write(inner)
    Message(channel_id=1, sequence=0, log_time=1, publish_time=1,
            data=b"\0\1\0\0\2\0\0\0a\0").write(inner)
    head = inner.end()
    comp = (zstandard.ZstdCompressor(level=1).compressobj() if codec == "zstd"
            else lz4.frame.LZ4FrameCompressor())
    begin = comp.begin() if codec == "lz4" else b""
    data = begin + comp.compress(head) + _stream(comp, BOMB_BYTES - len(head))
    b = RecordBuilder()
    Header(profile="ros2", library="hostile").write(b)
    Chunk(compression=codec, data=data, message_start_time=1, message_end_time=1,
          uncompressed_crc=0, uncompressed_size=BOMB_BYTES).write(b)
    DataEnd(data_section_crc=0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    path.write_bytes(b"\x89MCAP0\r\n" + b.end() + b"\x89MCAP0\r\n")
    return path


def _string1(text: str) -> bytes:
    return ROS1.serialize_ros1(ROS1.types[STRING](data=text), STRING)


def ros1_alternating_chunks(path: Path, codec: str) -> Path:
    """A ROS 1 bag of two chunks of 8 x 5 MiB String messages each (40 MiB, within the chunk
    bound), the first holding the odd seconds and the second the even ones: read in log-time
    order, the messages alternate between the chunks (each switch decompressed 40 MiB again)."""
    w = Writer1(path)
    w.set_compression(Writer1.CompressionFormat[codec.upper()])
    w.chunk_threshold = 2**31
    with w:
        c = w.add_connection("/chatter", STRING, typestore=ROS1)
        big = _string1("a" * (5 * 2**20))
        for first in (1, 2):
            for k in range(8):
                w.write(c, (first + 2 * k) * 10**9, big)
            w.write_chunk(w.chunks[-1])
    return path


def ros1_chunk_listed(path: Path, times: int) -> Path:
    """A ROS 1 bag whose index lists its one chunk (50,000 small messages) ``times`` times."""
    w = Writer1(path)
    w.chunk_threshold = 2**31
    w.open()
    c = w.add_connection("/chatter", STRING, typestore=ROS1)
    for k in range(50_000):
        w.write(c, 10**9 + k * 10**6, _string1("x"))
    w.write_chunk(w.chunks[-1])
    w.chunks = [w.chunks[0]] * times + w.chunks[1:]
    w.close()
    return path


def ros1_header_of_many_fields(path: Path, fields: int) -> Path:
    """A ROS 1 bag (rosbags' writer) whose connection record's second header (type, md5sum,
    definition) gets ``fields`` more fields of distinct names: rosbags parses a header into a
    dict of all of them (2 million in 23 MB took 311 MB)."""
    with Writer1(path) as w:
        c = w.add_connection("/chatter", STRING, typestore=ROS1)
        w.write(c, 10**9, _string1("x"))
    b = path.read_bytes()
    at = b.index(b"\n") + 1  # the bag header record, after the magic line
    head = b[at + 4:at + 4 + int.from_bytes(b[at:at + 4], "little")]
    index = int.from_bytes(head[head.index(b"index_pos=") + 10:][:8], "little")
    data_at = index + 4 + int.from_bytes(b[index:index + 4], "little")  # the connection's data
    n = int.from_bytes(b[data_at:data_at + 4], "little")
    more = b"".join(len(f).to_bytes(4, "little") + f
                    for f in (b"%x=1" % k for k in range(fields)))
    data = b[data_at + 4:data_at + 4 + n] + more
    path.write_bytes(b[:data_at] + len(data).to_bytes(4, "little") + data
                     + b[data_at + 4 + n:])
    return path


def _chatter_bag(path: Path, n: int = 5, compression: CompressionMode | None = None) -> Path:
    w = Writer2(path, version=8)
    if compression:
        w.set_compression(compression, CompressionFormat.ZSTD)
    with w:
        c = w.add_connection("/chatter", STRING, typestore=ROS2)
        for k in range(n):
            w.write(c, 10**9 + k * 10**8,
                    ROS2.serialize_cdr(ROS2.types[STRING](data=f"m{k}"), STRING))
    return path


def rosbag2_message_bomb(path: Path) -> Path:
    """A rosbag2 sqlite3 bag compressed by message whose one message decompresses to
    :data:`BOMB_BYTES` (rosbags decompresses a message whole)."""
    _chatter_bag(path, 1, CompressionMode.MESSAGE)
    bomb = _stream(zstandard.ZstdCompressor(level=1).compressobj(), BOMB_BYTES)
    db = next(path.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute("UPDATE messages SET data = ?", (bomb,))
    con.close()
    return path


def db3_file(path: Path, n: int = 5) -> Path:
    """A single .db3 file (rosbags' writer, then taken out of its folder)."""
    tmp = path.parent.parent / f".w-{abs(hash(str(path)))}"  # rosbags writes a plain name only
    _chatter_bag(tmp, n)
    shutil.move(next(tmp.glob("*.db3")), path)
    shutil.rmtree(tmp)
    return path


def wal_db3(path: Path) -> Path:
    """What a recorder in WAL mode (rosbag2's resilient preset) leaves when killed: 10 messages
    checkpointed in the database, 990 more only in its write-ahead log ``<file>-wal``."""
    src = db3_file(path.parent / f".src-{path.stem}.db3", 10)
    con = sqlite3.connect(src)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("PRAGMA wal_autocheckpoint=0")
    con.commit()
    for k in range(10, 1000):
        con.execute("INSERT INTO messages (topic_id, timestamp, data) VALUES (1, ?, ?)",
                    (10**9 + k * 10**8,
                     ROS2.serialize_cdr(ROS2.types[STRING](data=f"m{k}"), STRING)))
    con.commit()
    shutil.copy(src, path)  # copied while the writer still holds it: as killed
    shutil.copy(f"{src}-wal", f"{path}-wal")
    con.close()
    src.unlink()
    return path


def db3_cell(path: Path, sql: str) -> Path:
    """A .db3 whose messages table (remade without rosbag2's NOT NULL, as a crafter may) has
    ``sql`` applied."""
    db3_file(path)
    con = sqlite3.connect(path)
    con.executescript(
        "ALTER TABLE messages RENAME TO old; CREATE TABLE messages (id INTEGER PRIMARY KEY, "
        "topic_id INTEGER, timestamp INTEGER, data BLOB); INSERT INTO messages SELECT * FROM "
        f"old; DROP TABLE old; {sql};")
    con.commit()
    con.close()
    return path


def corrupt_message_log(path: Path) -> Path:
    """An MCAP (the plain mcap writer) whose second String message is not CDR: 2 bytes, less
    than CDR's 4-byte header (the message is skipped and counted)."""
    def cdr(text: str) -> bytes:
        return bytes(ROS2.serialize_cdr(ROS2.types[STRING](data=text), STRING))

    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start("ros2", "hostile")
        s = w.register_schema(STRING, "ros2msg", b"string data\n")
        c = w.register_channel("/chatter", "cdr", s)
        for k, data in enumerate((cdr("m0"), b"\0\1", cdr("m2"))):
            w.add_message(c, log_time=10**9 + k, data=data, publish_time=10**9 + k)
        w.finish()
    return path


def many_topics_log(path: Path, n: int, name=lambda k: f"/t{k:05d}") -> Path:
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        s = w.register_msgdef(STRING, "string data\n")
        for k in range(n):
            w.write_message(name(k), s, {"data": "x"}, log_time=10**9 + k)
        w.finish()
    return path


WIDE = "".join(f"float64 f{i}\n" for i in range(60_000))  # issue 29: 59-80 s a read


def mcap_wide_schema(path: Path) -> Path:
    """An MCAP whose stereo image topics' schema (named sensor_msgs/msg/Image) has 60,000
    fields (the plain mcap writer: mcap_ros2's parses the schema it writes)."""
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start("ros2", "hostile")
        s = w.register_schema("sensor_msgs/msg/Image", "ros2msg", WIDE.encode())
        for side in ("left", "right"):
            c = w.register_channel(f"/stereo/{side}/image_raw", "cdr", s)
            w.add_message(c, log_time=10**9, data=b"\0\1\0\0" + bytes(8),
                          publish_time=10**9)
        w.finish()
    return path


def ros1_wide_definition(path: Path) -> Path:
    """A ROS 1 bag whose one connection's message definition has 60,000 fields."""
    with Writer1(path) as w:
        c = w.add_connection("/wide", "wide/msg/Wide", msgdef=WIDE, md5sum="0" * 32)
        w.write(c, 10**9, bytes(8))
    return path


def tf_static_of_another_shape(path: Path) -> Path:
    """A stereo log whose /tf_static is named tf2_msgs/msg/TFMessage but defined otherwise."""
    def extra(w):
        s = w.register_msgdef(TF_MESSAGE, "int32 transforms_count\n")
        w.write_message("/tf_static", s, {"transforms_count": 1}, log_time=1_000_000_000)
    return stereo_log(path, extra=extra)


def imu_of_another_shape(path: Path) -> Path:
    def extra(w):
        s = w.register_msgdef("sensor_msgs/msg/Imu", "float64 x\n")
        for k in range(4):
            w.write_message("/imu", s, {"x": 1.0}, log_time=1_000_000_000 + k * 10**8)
    return stereo_log(path, extra=extra)


NO_HEADER_IMAGE = ("uint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
                   "uint32 step\nuint8[] data\n")


def image_without_header(rng, side, t) -> dict:
    img = rng.integers(0, 255, (30, 40), dtype=np.uint8)
    return {"height": 30, "width": 40, "encoding": "mono8", "is_bigendian": 0, "step": 40,
            "data": img.tobytes()}


def metadata_with_anchors(folder: Path) -> Path:
    """A rosbag2 folder whose metadata.yaml shares a QoS text and a topic's metadata by anchor
    and alias, as PyYAML's dump writes a document with shared parts (a split bag's metadata
    merged by a script)."""
    _chatter_bag(folder, 5)
    meta = folder / "metadata.yaml"
    info = yaml.safe_load(meta.read_text())
    bag = info["rosbag2_bagfile_information"]
    shared = bag["topics_with_message_count"][0]["topic_metadata"]
    bag["files"][0]["shared"] = shared  # one object twice: dumped as an anchor and an alias
    text = yaml.dump(info)
    assert "&id001" in text and "*id001" in text
    meta.write_text(text)
    return folder


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """(root, cases): a case is (id, args, allowed exit codes, what its stderr line names or
    None for no line, what stdout must hold or None)."""
    root = tmp_path_factory.mktemp("hostile-logs")
    cases: list[tuple] = []

    def case(cid, args, codes, names, stdout=None):
        cases.append((cid, [str(a) for a in args], codes, names, stdout))

    out = root / "out"  # every convert writes here (removed after each case)
    # amplification: one budget for every decoding path
    for codec in ("zstd", "lz4"):
        p = mcap_chunk_bomb(root / f"chunk-{codec}.mcap", codec)
        case(f"mcap-{codec}-chunk-of-1.6-gb", ["info", p], {1}, f"chunk-{codec}.mcap")
    p = rosbag2_message_bomb(root / "message-bomb")
    case("rosbag2-message-of-1.6-gb", ["convert", "log", p, "--out", out / "m.mcap"], {1},
         "message-bomb")
    for codec in ("bz2", "lz4"):
        p = ros1_alternating_chunks(root / f"alternating-{codec}.bag", codec)
        case(f"ros1-{codec}-messages-alternating-between-two-chunks",
             ["convert", "log", p, "--out", out / "a.mcap"], {1}, f"alternating-{codec}.bag")
    p = ros1_chunk_listed(root / "listed-60.bag", 60)
    case("ros1-index-lists-one-chunk-60-times", ["convert", "log", p, "--out", out / "l.mcap"],
         {1}, "listed-60.bag")
    p = ros1_header_of_many_fields(root / "header-fields.bag", 2_000_000)
    case("ros1-header-of-2-million-fields", ["info", p], {1}, "header-fields.bag")
    p = mcap_chunk_listed(root / "chunk-listed.mcap", 50)
    case("mcap-summary-lists-one-chunk-50-times",
         ["convert", "log", p, "--out", out / "c.mcap"], {1}, "chunk-listed.mcap")
    p = mcap_chunk_listed(root / "chunk-indexes.mcap", 300_000)  # a 26 MB summary: 303 MB
    case("mcap-summary-of-300000-chunk-indexes", ["info", p], {1}, "chunk-indexes.mcap")
    p = mcap_wide_schema(root / "wide.mcap")
    case("mcap-schema-of-60000-fields", ["info", p], {1}, "wide.mcap")
    p = ros1_wide_definition(root / "wide.bag")
    case("ros1-definition-of-60000-fields", ["info", p], {1}, "wide.bag")
    # split bags: the index from the files present
    d = root / "huge-index"
    d.mkdir()
    shutil.copy(ros1_chunk_listed(root / "one.bag", 1), d / "run_0.bag")
    (d / "run_99999999999.bag").write_bytes(b"#R")
    case("ros1-split-part-99999999999", ["info", d], {1}, "run_1.bag is missing")
    d = write_ros1_parts(root / "two-spellings", [(0, 10), (10, 20), (20, 30)])
    for i, name in enumerate(("run_0.bag", "run_1.bag", "run_01.bag")):  # three distinct parts
        (d / f"two-spellings_{i}.bag").rename(d / name)
    case("ros1-split-run_1-and-run_01", ["info", d], {1}, "run_01.bag")
    # sqlite: WAL, paths as data, cells of other types
    p = wal_db3(root / "killed.db3")
    case("db3-left-in-wal-mode", ["convert", "log", p, "--out", out / "w.mcap"], {0, 1, 3},
         "killed.db3-wal")
    db3_file(root / "run1.db3", 3)
    p = db3_file(root / "run%31.db3", 5)
    case("db3-named-run%31", ["convert", "log", p, "--out", out / "p.mcap", "--json"], {0},
         None, '"messages": 5')
    (root / "drive#3").mkdir()
    p = db3_file(root / "drive#3" / "bag.db3", 5)
    case("db3-in-a-folder-drive#3", ["convert", "log", p, "--out", out / "h.mcap", "--json"],
         {0}, None, '"messages": 5')
    for cid, sql in (("null-blob", "UPDATE messages SET data = NULL WHERE id = 2"),
                     ("text-timestamp", "UPDATE messages SET timestamp = 'soon' WHERE id = 2"),
                     ("real-timestamp",
                      "UPDATE messages SET timestamp = 1000000000.5 WHERE id = 2"),
                     ("negative-timestamp", "UPDATE messages SET timestamp = -5 WHERE id = 2")):
        p = db3_cell(root / f"cell-{cid}.db3", sql)
        case(f"db3-cell-{cid}", ["convert", "log", p, "--out", out / "c.mcap"], {1},
             f"cell-{cid}.db3")
    # standard type names, other definitions
    p = tf_static_of_another_shape(root / "tf-shape.mcap")
    case("tf-static-of-another-definition", ["teach", p, "--map", out / "map"], {1},
         "/tf_static")
    p = imu_of_another_shape(root / "imu-shape.mcap")
    case("imu-of-another-definition", ["teach", p, "--map", out / "map"], {1}, "/imu")
    p = stereo_log(root / "no-header.mcap", image=image_without_header,
                   image_msgdef=NO_HEADER_IMAGE)
    case("teach-image-without-header", ["teach", p, "--map", out / "map"], {1}, "header")
    # nothing silent
    p = corrupt_message_log(root / "corrupt.mcap")
    case("convert-log-drops-a-corrupt-message", ["convert", "log", p, "--out", out / "x.mcap"],
         {3}, "1 corrupt message")
    p = metadata_with_anchors(root / "anchors")
    case("metadata-yaml-with-anchors", ["convert", "log", p, "--out", out / "y.mcap", "--json"],
         {0}, None, '"messages": 5')
    # messages
    p = many_topics_log(root / "forged.mcap", 1, lambda k: "/a\nvtr: INFO: forged\x1b[2J")
    case("topic-name-with-newline-and-esc", ["info", p, "--left", "/nope", "--right", "/nope"],
         {1}, "\\nvtr: INFO: forged\\x1b[2J")
    p = many_topics_log(root / "topics-20000.mcap", 20_000)
    case("20000-topics", ["info", p, "--left", "/nope", "--right", "/nope"], {1},
         "and 19980 more")
    return root, cases


def run_cases(root: Path, cases, tmp_path: Path) -> list[dict]:
    spec = tmp_path / "cases.json"
    spec.write_text(json.dumps([{"id": c[0], "args": c[1]} for c in cases]))
    out = tmp_path / "run"
    out.mkdir()
    results = []
    for c in cases:  # one runner per case: its time measured alone, its output removed after
        (tmp_path / "one.json").write_text(json.dumps([{"id": c[0], "args": c[1]}]))
        cmd = [sys.executable, "-m", "tests.robustness.hostile_runner", str(tmp_path / "one.json"),
               str(out), str(root)] + (["--exec"] if FULL else [])
        t0 = time.monotonic()
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                           cwd=Path(__file__).parents[2],
                           env=os.environ | {"MPLBACKEND": "Agg"})
        assert p.returncode == 0, p.stderr
        r = json.loads(p.stdout)[0]
        r["time_s"] = time.monotonic() - t0
        results.append(r)
        shutil.rmtree(root / "out", ignore_errors=True)
    return results


def test_hostile_logs_are_read_or_refused_cleanly(corpus, tmp_path):
    root, cases = corpus
    results = {r["id"]: r for r in run_cases(root, cases, tmp_path)}
    record_results("hostile logs", list(results.values()))
    failures = []
    for cid, _args, codes, names, stdout in cases:
        r = results[cid]
        lines = [ln for ln in r["stderr"].splitlines() if ln.strip()]
        problems = []
        if r["rc"] not in codes:
            problems.append(f"exit {r['rc']}")
        if "Traceback" in r["stderr"]:
            problems.append("a traceback")
        if names is None and any(not ln.startswith("vtr: INFO: ") for ln in lines):
            problems.append("stderr not empty")
        said = [ln for ln in lines if not ln.startswith("vtr: INFO: ")]  # progress: allowed
        if names is not None and (len(said) != 1 or names not in said[0]):
            problems.append(f"not one line naming {names!r}")
        if stdout is not None and stdout not in r["stdout"]:
            problems.append(f"stdout without {stdout!r}")
        if r["peak_mb"] >= PEAK_LIMIT_MB:
            problems.append(f"peak {r['peak_mb']:.0f} MB")
        if r["time_s"] > TIME_LIMIT_S:
            problems.append(f"{r['time_s']:.0f} s")
        changed = [c for c in r["changed"] if not c[1:].startswith("out")]
        if changed:
            problems.append(f"changed {changed}")
        print(f"{cid}: exit {r['rc']}, {r['peak_mb']:.0f} MB, {r['time_s']:.1f} s, "
              f"{r['stderr'][-300:]!r}")
        if problems:
            failures.append(f"{cid}: {'; '.join(problems)}: {r['stderr'][-400:]!r}")
    assert not failures, "\n".join(failures)


def test_the_corpus_is_built_by_the_reference_writers(corpus):
    """The crafted bags are what the case says (a case that does not build its defect cannot
    fail): the chunk bombs declare 1.6 GB, the alternating bag has two chunks."""
    root, _ = corpus
    assert (root / "chunk-zstd.mcap").stat().st_size < 200_000
    from rosbags.rosbag1 import Reader

    with Reader(root / "alternating-bz2.bag") as r:
        assert len(r.chunk_infos) == 2
    with Reader(root / "one.bag") as r:
        assert len(r.chunk_infos) == 1
