"""Reading ROS 2 logs in MCAP: a ``.mcap`` file or a rosbag2 folder (``metadata.yaml`` + ``.mcap``).

Messages are streamed (memory does not grow with the log's length). A damaged or truncated file
raises :class:`~vtr_cli.errors.LogError` saying how many messages were readable before the damage.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from vtr_cli.errors import LogError

MCAP_MAGIC = b"\x89MCAP0\r\n"
_READ_ERRORS = (McapError, struct.error, EOFError, ValueError, KeyError, IndexError, OSError)


@dataclass(frozen=True, order=True)
class TopicInfo:
    """A topic of a log: its name, message type and message count."""

    name: str
    type: str
    count: int


@dataclass(frozen=True)
class LogMessage:
    """One decoded message: topic, type, log time (ns) and the decoded ROS message."""

    topic: str
    type: str
    log_time_ns: int
    msg: Any


def resolve_mcap(path: Path) -> Path:
    """The ``.mcap`` file of a log path: the file itself, or the one a rosbag2 folder lists."""
    path = Path(path)
    if path.is_dir():
        meta = path / "metadata.yaml"
        names: list[str] = []
        if meta.is_file():
            try:
                info = yaml.safe_load(meta.read_text(encoding="utf-8"))
                bag = info["rosbag2_bagfile_information"]
                if bag.get("storage_identifier", "mcap") != "mcap":
                    raise LogError(f"{meta}: storage is {bag['storage_identifier']!r}, not mcap; "
                                   "convert the bag to MCAP (ros2 bag convert)")
                names = list(bag.get("relative_file_paths") or [])
            except (yaml.YAMLError, KeyError, TypeError, AttributeError):
                raise LogError(f"{meta}: not a rosbag2 metadata.yaml") from None
        files = [path / n for n in names if (path / n).is_file()] or sorted(path.glob("*.mcap"))
        if not files:
            raise LogError(f"{path}: rosbag2 folder without its .mcap file "
                           f"({', '.join(names) or 'none listed'}); copy the .mcap into it")
        if len(files) > 1:
            raise LogError(f"{path}: split bags ({len(files)} files) are not supported yet; "
                           "merge them with `mcap merge`")
        return files[0]
    if not path.exists():
        raise LogError(f"{path}: no such log file or folder")
    return path


class Log:
    """An MCAP log opened for reading: topics, and decoded messages of chosen topics."""

    def __init__(self, path: Path):
        self.path = resolve_mcap(path)
        try:
            with open(self.path, "rb") as f:
                head = f.read(len(MCAP_MAGIC))
        except OSError as exc:
            raise LogError(f"{self.path}: cannot read ({exc.strerror})") from None
        if not head:
            raise LogError(f"{self.path}: empty file; it is not an MCAP log")
        if head != MCAP_MAGIC:
            raise LogError(f"{self.path}: not an MCAP file (ROS 2 bags must use MCAP storage; "
                           "convert db3 bags with `ros2 bag convert`)")
        self._summary = None
        self.indexed = False
        try:
            with open(self.path, "rb") as f:
                self._summary = SeekingReader(f).get_summary()
            self.indexed = self._summary is not None
        except _READ_ERRORS:
            self._summary = None  # truncated: no footer; fall back to a linear scan
        self._topics: list[TopicInfo] | None = None

    def topics(self) -> list[TopicInfo]:
        """Topics with their types and message counts (from the index, or by a linear scan)."""
        if self._topics is None:
            if self.indexed and self._summary.statistics is not None:
                s = self._summary
                counts = s.statistics.channel_message_counts
                self._topics = sorted(
                    TopicInfo(c.topic, s.schemas[c.schema_id].name if c.schema_id else "",
                              counts.get(cid, 0))
                    for cid, c in s.channels.items())
            else:
                self._topics = self._scan_topics()
        return self._topics

    def _scan_topics(self) -> list[TopicInfo]:
        schemas: dict[int, str] = {}
        channels: dict[int, Channel] = {}
        counts: Counter[int] = Counter()
        with open(self.path, "rb") as f:
            try:
                for rec in StreamReader(f, skip_magic=False).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        counts[rec.channel_id] += 1
            except _READ_ERRORS:
                pass  # what was readable is listed; reading messages will say where it broke
        return sorted(TopicInfo(c.topic, schemas.get(c.schema_id, ""), counts[cid])
                      for cid, c in channels.items())

    def metadata(self) -> dict[str, dict[str, str]]:
        """The log's MCAP metadata records, by name (empty when it has none, or no index)."""
        if not self.indexed:
            return {}
        try:
            with open(self.path, "rb") as f:
                return {m.name: dict(m.metadata) for m in SeekingReader(f).iter_metadata()}
        except _READ_ERRORS:
            return {}

    def topic_type(self, topic: str) -> str | None:
        return next((t.type for t in self.topics() if t.name == topic), None)

    def duration_ns(self) -> int:
        s = self._summary
        if s is not None and s.statistics is not None and s.statistics.message_count:
            return int(s.statistics.message_end_time - s.statistics.message_start_time)
        return 0

    def messages(self, topics: Iterable[str]) -> Iterator[LogMessage]:
        """Decoded messages of ``topics`` in log-time order, streamed."""
        wanted = list(topics)
        n = 0
        with open(self.path, "rb") as f:
            reader = (SeekingReader(f, decoder_factories=[DecoderFactory()]) if self.indexed
                      else NonSeekingReader(f, decoder_factories=[DecoderFactory()]))
            it = reader.iter_decoded_messages(topics=wanted, log_time_order=True)
            while True:
                try:
                    schema, channel, message, decoded = next(it)
                except StopIteration:
                    return
                except _READ_ERRORS as exc:
                    raise LogError(
                        f"{self.path}: truncated or damaged after {n} readable messages of "
                        f"{', '.join(wanted)} ({exc.__class__.__name__}); re-record it or "
                        "recover it with `mcap recover`") from None
                n += 1
                yield LogMessage(channel.topic, schema.name if schema else "",
                                 int(message.log_time), decoded)
