"""Bags written by rosbags' own writers from an MCAP log, so vtr's readers are tested against a
reference writer, never only against themselves: ROS 1 (plain, bz2 or lz4 chunks), rosbag2
sqlite3 or MCAP, and split rosbag2 bags (N files and one metadata.yaml listing them in order)."""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import yaml
from rosbags.convert.converter import migrate_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

FORMATS = ("mcap", "ros1", "ros1-bz2", "ros1-lz4", "split-ros1", "db3", "split-db3",
           "split-mcap", "db3-zstd-file", "mcap-zstd-message")


def _ros1_store():
    store = get_typestore(Stores.ROS1_NOETIC)  # Noetic's store lacks tf2_msgs: ROS 1's text
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                      "tf2_msgs/msg/TFMessage"))
    return store


def write_ros1(src: Path, out: Path, compression: str | None = None, parts: int = 1) -> Path:
    """``src`` (MCAP) as a ROS 1 bag: each message migrated to its ROS 1 definition (Header
    gains ``seq``, CameraInfo's ``d k r p`` become ``D K R P``) by rosbags' converter. With
    ``parts`` > 1: the folder ``out`` of ``<name>_0.bag`` ... as ``rosbag record --split``."""
    store = _ros1_store()
    cache: dict = {}
    if parts > 1:
        out.mkdir(parents=True)
    with AnyReader([src]) as reader:
        msgs = list(reader.messages())
        size = -(-len(msgs) // parts)
        for i in range(parts):
            writer = Writer1(out / f"{out.name}_{i}.bag" if parts > 1 else out)
            if compression:
                writer.set_compression(Writer1.CompressionFormat[compression.upper()])
            with writer:
                conns = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store)
                         for c in reader.connections}
                for c, t, raw in msgs[i * size:(i + 1) * size]:
                    msg = migrate_message(reader.typestore, store, c.msgtype, c.msgtype, cache,
                                          reader.deserialize(raw, c.msgtype))
                    writer.write(conns[c.id], t, store.serialize_ros1(msg, c.msgtype))
    return out


def write_rosbag2(src: Path, out: Path, storage: str = "sqlite3", parts: int = 1,
                  compression: str | None = None) -> Path:
    """``src`` (MCAP) as a rosbag2 folder ``out`` of ``parts`` files (``<name>_<i>.db3`` or
    ``.mcap``, consecutive slices of the log, every file with every topic), written part by part
    with rosbags' writer and listed in one metadata.yaml, as ``ros2 bag record --max-bag-size``
    leaves them; ``compression`` ``file`` or ``message``: zstd, as ``--compression-mode``."""
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with AnyReader([src]) as reader:
        msgs = list(reader.messages())
        size = -(-len(msgs) // parts)
        out.mkdir(parents=True)
        metas = []
        for i in range(parts):
            part = out.parent / f".{out.name}-part" / f"{out.name}_{i}"
            part.parent.mkdir(exist_ok=True)
            writer = Writer2(part, version=8, storage_plugin=plugin)
            if compression:
                writer.set_compression(CompressionMode[compression.upper()],
                                       CompressionFormat.ZSTD)
            with writer:
                conns = {c.id: writer.add_connection(c.topic, c.msgtype,
                                                     typestore=reader.typestore)
                         for c in reader.connections}
                for c, t, raw in msgs[i * size:(i + 1) * size]:
                    writer.write(conns[c.id], t, raw)
            meta = yaml.safe_load((part / "metadata.yaml").read_text())
            metas.append(meta["rosbag2_bagfile_information"])
            for f in meta["rosbag2_bagfile_information"]["relative_file_paths"]:
                shutil.move(part / f, out / f)
        shutil.rmtree(out.parent / f".{out.name}-part")
    counts: Counter[str] = Counter()
    for m in metas:
        for t in m["topics_with_message_count"]:
            counts[t["topic_metadata"]["name"]] += t["message_count"]
    start = min(m["starting_time"]["nanoseconds_since_epoch"] for m in metas if m["message_count"])
    end = max(m["starting_time"]["nanoseconds_since_epoch"] + m["duration"]["nanoseconds"]
              for m in metas if m["message_count"])
    info = dict(metas[0])
    info.update({
        "relative_file_paths": [f for m in metas for f in m["relative_file_paths"]],
        "files": [f for m in metas for f in m["files"]],
        "message_count": sum(m["message_count"] for m in metas),
        "starting_time": {"nanoseconds_since_epoch": start},
        "duration": {"nanoseconds": end - start},
        "topics_with_message_count": [
            {**t, "message_count": counts[t["topic_metadata"]["name"]]}
            for t in metas[0]["topics_with_message_count"]]})
    (out / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))
    return out


def write_format(src: Path, fmt: str, out_dir: Path) -> Path:
    """``src`` (MCAP) written in one of :data:`FORMATS` under ``out_dir``; the log's path."""
    if fmt == "mcap":
        return src
    if fmt.startswith("ros1"):
        return write_ros1(src, out_dir / f"{fmt}.bag", fmt[5:] or None)
    if fmt == "split-ros1":
        return write_ros1(src, out_dir / fmt, parts=3)
    storage = "mcap" if "mcap" in fmt else "sqlite3"
    compression = fmt.rsplit("-", 1)[1] if "zstd" in fmt else None
    return write_rosbag2(src, out_dir / fmt, storage, 3 if fmt.startswith("split") else 1,
                         compression)


def write_ros1_parts(folder: Path, spans_s: list[tuple[float, float]], per_part: int = 40) -> Path:
    """A ROS 1 split bag written by rosbags' writer: ``<name>_<i>.bag`` per (start, end) span in
    seconds, each ``per_part`` + i String messages spread over its span (no two parts alike),
    the spans overlapping as a test needs them."""
    store = get_typestore(Stores.ROS1_NOETIC)
    string = store.types["std_msgs/msg/String"]
    folder.mkdir()
    for i, (a, b) in enumerate(spans_s):
        with Writer1(folder / f"{folder.name}_{i}.bag") as w:
            conn = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
            for t in np.linspace(a, b, per_part + i):
                w.write(conn, int(t * 1e9),
                        store.serialize_ros1(string(data=f"{i} {t:.3f}"), "std_msgs/msg/String"))
    return folder
