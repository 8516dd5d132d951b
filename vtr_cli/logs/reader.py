"""Reading ROS 2 logs in MCAP: a ``.mcap`` file or a rosbag2 folder (``metadata.yaml`` + ``.mcap``).

Messages are streamed (memory does not grow with the log's length). A damaged or truncated file
raises :class:`~vtr_cli.errors.LogError` saying how many messages were readable before the damage.
"""

from __future__ import annotations

import contextlib
import heapq
import io
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap_ros2.decoder import DecoderFactory

from vtr_cli.errors import LimitError, LogError
from vtr_cli.logs.images import MAX_IMAGE_BYTES
from vtr_cli.logs.messages import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE

MCAP_MAGIC = b"\x89MCAP0\r\n"
# A damaged file makes the mcap library (and the decompressors and schema parser under it) raise
# almost anything: McapError, struct.error, ZstdError, KeyError, NameError, MemoryError, ... The
# input is untrusted bytes, so the reading layer treats any Exception from it as damage.
_READ_ERRORS = (Exception,)
# A log without an index (truncated, or never finished) is read in file order and put in log-time
# order within a window of this many messages / payload bytes: recorders write messages as they
# arrive, so file order is log-time order up to a few messages; the window bounds the memory.
REORDER_MESSAGES = 64
REORDER_BYTES = 64 * 2**20
# The largest payload a message of each type may have, checked before it is decoded (a decoded
# array of floats takes ~30 bytes an element): the largest image vtr accepts, a CameraInfo with
# OpenCV's largest distortion model (~ 700 bytes) with room for long frame names; other types.
MAX_MESSAGE_BYTES = {IMAGE: MAX_IMAGE_BYTES + 65536, COMPRESSED_IMAGE: MAX_IMAGE_BYTES + 65536,
                     CAMERA_INFO: 65536}
MAX_OTHER_MESSAGE_BYTES = 16 * 2**20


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

    def __init__(self, path: Path, strict: bool = False):
        self.path = resolve_mcap(path)
        self.strict = strict
        self.skipped = 0  # messages that could not be decoded and were left out (not strict)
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
                self._summary = SeekingReader(f, validate_crcs=True).get_summary()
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
                    TopicInfo(c.topic, s.schemas[c.schema_id].name
                              if c.schema_id in s.schemas else "",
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
                for rec in StreamReader(f, skip_magic=False, validate_crcs=True).records:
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
        """Decoded messages of ``topics`` in log-time order, streamed.

        A message whose payload does not decode is skipped and counted in :attr:`skipped`, or,
        with ``strict``, stops the read. A damaged schema, or damage to the file's framing
        (truncation, a broken chunk), is always an error saying how far reading got.
        """
        wanted = list(topics)
        n = 0
        decoders: dict[int, Any] = {}
        with open(self.path, "rb") as f:
            if self.indexed:  # the index gives log-time order chunk by chunk
                it = SeekingReader(f, validate_crcs=True).iter_messages(
                    topics=wanted, log_time_order=True)
            else:  # the library would sort the whole file in memory first: stream it
                it = _reordered(NonSeekingReader(f, validate_crcs=True).iter_messages(
                    topics=wanted, log_time_order=False))
            while True:
                try:
                    schema, channel, message = next(it)
                except StopIteration:
                    return
                except _READ_ERRORS as exc:
                    what = ("a chunk's CRC does not match its data (damaged on disk or in "
                            "transfer)" if isinstance(exc, CRCValidationError) else
                            exc.__class__.__name__)
                    raise LogError(
                        f"{self.path}: truncated or damaged after {n} readable messages of "
                        f"{', '.join(wanted)} ({what}); re-record it or recover it with "
                        "`mcap recover`") from None
                decoded = self._decode(decoders, schema, channel, message)
                if decoded is None:
                    continue
                n += 1
                yield LogMessage(channel.topic, schema.name if schema else "",
                                 int(message.log_time), decoded)

    def _decode(self, decoders: dict[int, Any], schema: Schema | None, channel: Channel,
                message: Message) -> Any:
        """The decoded ROS 2 message, or None when it is corrupt and may be skipped."""
        key = schema.id if schema is not None else -1
        if key not in decoders:
            try:
                # the schema parser prints its complaints to stdout, which carries our results,
                # and to stderr, where our one error line follows
                with contextlib.redirect_stdout(io.StringIO()), \
                        contextlib.redirect_stderr(io.StringIO()):
                    decoders[key] = DecoderFactory().decoder_for(channel.message_encoding,
                                                                 schema)
            except _READ_ERRORS:
                decoders[key] = None
            if decoders[key] is None:
                raise LogError(f"{self.path}: {channel.topic}: the message definition "
                               f"({schema.name if schema else 'none'}, "
                               f"{channel.message_encoding}) is damaged or not ROS 2 CDR; "
                               "re-record the log")
        type_name = schema.name if schema is not None else ""
        limit = MAX_MESSAGE_BYTES.get(type_name, MAX_OTHER_MESSAGE_BYTES)
        if len(message.data) > limit:
            raise LimitError(f"{self.path}: {channel.topic} message at log time "
                             f"{message.log_time} ns: {len(message.data)} bytes exceed vtr's "
                             f"limit of {limit} bytes for a {type_name or 'message'}; the log is "
                             "damaged or crafted")
        try:
            return decoders[key](message.data)
        except _READ_ERRORS as exc:
            where = f"{self.path}: {channel.topic} message at log time {message.log_time} ns"
            if self.strict:
                raise LogError(f"{where} is corrupt ({exc.__class__.__name__}); run without "
                               "--strict to skip corrupt messages") from None
            self.skipped += 1
            return None


def _reordered(records: Iterator[tuple[Schema | None, Channel, Message]]
               ) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """``records`` in log-time order within a window of :data:`REORDER_MESSAGES` messages and
    :data:`REORDER_BYTES` payload bytes (file order beyond it); an error in ``records`` comes
    after every message read before it."""
    heap: list[tuple[int, int, tuple]] = []
    held = 0
    seq = 0
    failure = None
    try:
        for rec in records:
            heapq.heappush(heap, (rec[2].log_time, seq, rec))
            seq += 1
            held += len(rec[2].data)
            while heap and (len(heap) > REORDER_MESSAGES or held > REORDER_BYTES):
                out = heapq.heappop(heap)[2]
                held -= len(out[2].data)
                yield out
    except _READ_ERRORS as exc:
        failure = exc
    while heap:
        yield heapq.heappop(heap)[2]
    if failure is not None:
        raise failure
