"""Reading logs: :func:`open_log` resolves a LOG path (an ``.mcap``, ROS 1 ``.bag`` or ``.db3``
file, a rosbag2 folder whose ``metadata.yaml`` lists its files, a split bag) and picks the reader;
:class:`Log` reads one MCAP file with the mcap library (the others: :mod:`vtr_cli.logs.bags`).

Messages are streamed (memory does not grow with the log's length). A damaged or truncated file
raises :class:`~vtr_cli.errors.LogError` saying how many messages were readable before the damage.
"""

from __future__ import annotations

import contextlib
import heapq
import io
import os
import re
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap_ros2.decoder import DecoderFactory

from vtr_cli.errors import LimitError, LogError, VtrError, listed, quoted
from vtr_cli.logs import budget
from vtr_cli.logs.base import (
    REPAIR_FIX,
    LogMessage,
    TopicInfo,
    check_message_size,
    check_shape,
    checked_topics,
    skip_corrupt,
)

if TYPE_CHECKING:
    from vtr_cli.logs.bags import BagLog, SplitLog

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


ROS1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
_MAGICS = {"mcap": MCAP_MAGIC, "ros1": ROS1_MAGIC, "sqlite3": SQLITE_MAGIC, "zstd": ZSTD_MAGIC}
_SUFFIXES = {".mcap": "mcap", ".bag": "ros1", ".db3": "sqlite3"}
_KINDS = {"mcap": "an MCAP file", "ros1": "a ROS 1 bag", "sqlite3": "a rosbag2 sqlite3 file",
          "zstd": "a zstd-compressed file"}
_STORAGE_IDS = {"mcap": "mcap", "sqlite3": "sqlite3"}  # rosbag2 storage_identifier -> storage
MAX_METADATA_BYTES = 4 * 1024 * 1024  # real ones are a few KB (~300 bytes a topic or file)


# a metadata.yaml's nodes with every alias expanded: a MAX_METADATA_BYTES document of the
# smallest nodes ("- a" a line) holds a million; anchors and aliases (legal YAML, which PyYAML's
# dump writes for shared parts) may share parts, but a few hundred bytes of nested aliases
# expand to billions ("billion laughs"), which any walk over the document would then visit
MAX_METADATA_NODES = 1_000_000


def _expanded(node, memo: dict[int, int]) -> int:
    """Nodes of ``node`` with every alias expanded (shared parts counted as often as used),
    each distinct node visited once; stops past :data:`MAX_METADATA_NODES`."""
    if id(node) in memo:
        return memo[id(node)]
    memo[id(node)] = 0  # a node within itself (a recursive alias): counted as it is reached
    if isinstance(node, yaml.MappingNode):
        n = 1 + sum(_expanded(k, memo) + _expanded(v, memo) for k, v in node.value)
    elif isinstance(node, yaml.SequenceNode):
        n = 1 + sum(_expanded(v, memo) for v in node.value)
    else:
        n = 1
    if n > MAX_METADATA_NODES:
        raise yaml.YAMLError(f"more than {MAX_METADATA_NODES} nodes with its aliases expanded")
    memo[id(node)] = n
    return n


def _bounded_yaml(text: str) -> Any:
    """``text`` read by PyYAML's safe loader, anchors and aliases included, refused when its
    aliases expand it past :data:`MAX_METADATA_NODES` (before anything is built of it)."""
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded(node, {})
        return loader.construct_document(node)
    finally:
        loader.dispose()


@dataclass(frozen=True)
class LogSource:
    """Where a log's messages are: its storage (``mcap``, ``sqlite3`` or ``ros1``) and its files
    in reading order (several for a split rosbag2 bag); ``path`` is what the user named."""

    path: Path
    storage: str
    files: tuple[Path, ...]
    compression: str = "none"  # rosbag2's zstd compression_mode: none, file or message


def _storage_of(file: Path) -> str | None:
    """The storage a file's first bytes announce (None: none vtr reads)."""
    try:
        with open(file, "rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise LogError(f"{file}: cannot read ({exc.strerror})") from None
    if not head:
        raise LogError(f"{file}: empty file; it is not an MCAP log, ROS 1 bag or sqlite3 bag")
    return next((k for k, magic in _MAGICS.items() if head.startswith(magic)), None)


def _metadata_files(folder: Path) -> tuple[str, list[Path], str]:
    """(storage, files in order, compression mode) of a rosbag2 folder's ``metadata.yaml``,
    checked: every listed file a plain name inside the folder (never an absolute path or one
    that leaves it)."""
    meta = folder / "metadata.yaml"
    try:
        if meta.is_symlink():
            raise LogError(f"{meta}: a link; copy the bag's own metadata.yaml into the folder")
        if meta.stat().st_size > MAX_METADATA_BYTES:
            raise LogError(f"{meta}: larger than {MAX_METADATA_BYTES >> 20} MB; not a rosbag2 "
                           "metadata.yaml")
        info = _bounded_yaml(meta.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError, RecursionError) as exc:  # nested past the parser
        if "aliases expanded" not in str(exc):
            raise LogError(f"{meta}: not a rosbag2 metadata.yaml ({exc.__class__.__name__})"
                           ) from None
        raise LogError(f"{meta}: {exc}, vtr's limit (a metadata.yaml of "
                       f"{MAX_METADATA_BYTES >> 20} MB holds at most that many); its anchors and "
                       "aliases nest past any bag's: write the metadata out in full") from None
    except OSError as exc:
        raise LogError(f"{meta}: cannot read ({exc.strerror})") from None
    bag = info.get("rosbag2_bagfile_information") if isinstance(info, dict) else None
    if not isinstance(bag, dict):
        raise LogError(f"{meta}: not a rosbag2 metadata.yaml (no rosbag2_bagfile_information)")
    ident = bag.get("storage_identifier", "mcap")
    if ident not in _STORAGE_IDS:
        raise LogError(f"{meta}: storage_identifier is {quoted(ident)}; vtr reads "
                       f"{' and '.join(_STORAGE_IDS)} (convert the bag with `ros2 bag convert`)")
    mode, fmt = str(bag.get("compression_mode") or "none").lower(), bag.get("compression_format")
    if mode not in ("none", "file", "message") or (mode != "none" and fmt != "zstd"):
        raise LogError(f"{meta}: compression {quoted(fmt)} in mode {quoted(mode)}; rosbag2 "
                       "compresses with zstd, by file or by message (decompress it with `ros2 bag "
                       "decompress`)")
    names = bag.get("relative_file_paths")
    if not isinstance(names, list) or not names \
            or not all(isinstance(n, str) and n for n in names):
        raise LogError(f"{meta}: relative_file_paths must be a list of file names, not "
                       f"{quoted(names)}")
    root = folder.resolve()
    files = []
    seen: dict[Path, int] = {}
    for i, name in enumerate(names):
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts:
            raise LogError(f"{meta}: relative_file_paths[{i}] {quoted(name)} leaves the bag "
                           "folder; list the bag's files by name")
        # rosbag2 before version 4 wrote "<bag>/<file>": the file is in the folder all the same
        file = folder / rel if (folder / rel).exists() or len(rel.parts) == 1 \
            else folder / rel.name
        if not file.is_file():
            what = (f"split bag part {name} ({i + 1} of {len(names)})" if len(names) > 1
                    else f"rosbag2 folder without its .{'db3' if ident == 'sqlite3' else ident} "
                    f"file ({name})")
            raise LogError(f"{folder}: {what} listed in metadata.yaml is missing; copy it into "
                           "the folder")
        if not file.resolve().is_relative_to(root):
            raise LogError(f"{meta}: relative_file_paths[{i}] {quoted(name)} is a link out of "
                           "the bag folder; copy the file into it")
        first = seen.setdefault(file.resolve(), i)
        if first != i:
            raise LogError(f"{meta}: relative_file_paths[{i}] {quoted(name)} is the file of "
                           f"relative_file_paths[{first}] {quoted(names[first])} again; list "
                           "each of the bag's files once")
        files.append(file)
    return _STORAGE_IDS[ident], files, mode


def _ros1_split(folder: Path, files: list[Path]) -> list[Path]:
    """The files of a ROS 1 split bag in order: ``rosbag record --split`` names them
    ``<name>_0.bag``, ``<name>_1.bag``, ... (ROS 1 has no metadata.yaml); any other set of files
    is refused rather than guessed at."""
    named = [re.fullmatch(r"(.+)_(\d+)\.bag", f.name) for f in files]
    prefixes = {m.group(1) for m in named if m}
    if not all(named) or len(prefixes) != 1:
        raise LogError(f"{folder}: {len(files)} log files and no metadata.yaml to say whether "
                       "and in which order they form one split bag; give one file, or the "
                       "rosbag2 folder with its metadata.yaml")
    index: dict[int, Path] = {}
    for m, f in zip(named, files, strict=True):
        if (twin := index.setdefault(int(m.group(2)), f)) is not f:
            raise LogError(f"{folder}: {twin.name} and {f.name} are both split bag part "
                           f"{int(m.group(2))}; rosbag record names each part once: remove "
                           "the one that is not a part")
    prefix = prefixes.pop()
    # the parts present, in order: 0, 1, ... up to one less than their number (never a range
    # up to the largest index a file's name claims)
    missing = next((i for i in range(len(index)) if i not in index), None)
    if missing is not None:
        raise LogError(f"{folder}: ROS 1 split bag part {prefix}_{missing}.bag is missing "
                       f"(the folder has {len(index)} parts, the last "
                       f"{quoted(index[max(index)].name)}); copy it into the folder")
    return [index[i] for i in range(len(index))]


def resolve_log(path: Path) -> LogSource:
    """The storage and files of a log path: an ``.mcap``, ROS 1 ``.bag`` or ``.db3`` file, a
    rosbag2 folder (its ``metadata.yaml`` lists the files, several for a split bag), or a folder
    of one log file or of a ROS 1 split bag's files."""
    path = Path(path)
    if path.is_dir():
        compression = "none"
        if (path / "metadata.yaml").exists():
            storage, files, compression = _metadata_files(path)
        else:
            files = sorted(p for p in path.iterdir() if p.suffix in _SUFFIXES and p.is_file())
            for f in files:
                if not f.resolve().is_relative_to(path.resolve()):
                    raise LogError(f"{f}: a link out of the folder; give the file it points to")
            if not files:
                raise LogError(f"{path}: rosbag2 folder without metadata.yaml or a log file "
                               "(.mcap, .db3, .bag); give the log's file or folder")
            if len(files) > 1:
                files = _ros1_split(path, files)
            storage = _SUFFIXES[files[0].suffix]
        expected = "zstd" if compression == "file" else storage
        for f in files:
            found = _storage_of(f)
            if found != expected:
                raise LogError(f"{f}: not {_KINDS[expected]}, as its folder says"
                               f"{f' (it is {_KINDS[found]})' if found else ''}; give the file "
                               "itself, or fix the folder's metadata.yaml")
        return LogSource(path, storage, tuple(files), compression)
    if not path.exists():
        raise LogError(f"{path}: no such log file or folder")
    if not path.is_file():
        raise LogError(f"{path}: not a regular file or a folder; give a log file or folder")
    storage = _storage_of(path)
    if storage in (None, "zstd"):
        raise LogError(f"{path}: not an MCAP file, ROS 1 bag or rosbag2 sqlite3 file (its first "
                       "bytes are none of theirs); is it a log?")
    return LogSource(path, storage, (path,))


def resolve_mcap(path: Path) -> Path:
    """The ``.mcap`` file of a log path: the file itself, or the one a rosbag2 folder lists."""
    src = resolve_log(path)
    if src.storage != "mcap" or len(src.files) != 1:
        raise LogError(f"{src.path}: a {src.storage} log of {len(src.files)} file(s), not one MCAP "
                       "file; open it with open_log")
    return src.files[0]


def open_log(path: Path, strict: bool = False) -> Log | BagLog | SplitLog:
    """The reader for any log vtr reads: one MCAP file with the mcap library (:class:`Log`),
    ROS 1 bags and sqlite3 bags with rosbags (:class:`~vtr_cli.logs.bags.BagLog`), a split bag's
    files read as one (:class:`~vtr_cli.logs.bags.SplitLog`). All have one interface: topics(),
    messages(topics) in log-time order, metadata(), duration_ns(), time_range_ns(), skipped."""
    from vtr_cli.logs.bags import SCRATCH, BagLog, SplitLog

    src = resolve_log(path)
    if src.compression == "file":  # decompressed once a run, bounded, then read as it is
        return BagLog(src.path, src.storage, strict, src.files,
                      SCRATCH.folder(src.path / "metadata.yaml", src.files))
    if src.compression != "none":  # rosbags decompresses each message as it reads it
        return BagLog(src.path, src.storage, strict, src.files)

    def one(file: Path):
        return Log(file, strict) if src.storage == "mcap" else BagLog(file, src.storage, strict)

    if len(src.files) == 1:
        return one(src.files[0])
    return SplitLog(src.path, src.storage, [one(f) for f in src.files], strict)


# an MCAP's summary section (schemas, channels, one index a chunk, statistics), parsed whole by
# the mcap library into objects of about 14 times its size: 4 MiB index 50,000 chunks, 50 GB
# of log at its writers' 1 MB chunks (rosbag2's: 768 KB)
MAX_SUMMARY_BYTES = 4 * 2**20
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc


def check_summary_size(path: Path, f) -> None:
    """Refuse (LimitError) an MCAP whose footer places a summary section of more than
    :data:`MAX_SUMMARY_BYTES` before it, before the library parses it; a file without a
    readable footer is left to the library (read linearly)."""
    size = os.fstat(f.fileno()).st_size
    if size < len(MCAP_MAGIC) + _FOOTER_BYTES:
        return
    f.seek(size - len(MCAP_MAGIC) - _FOOTER_BYTES)
    footer = f.read(_FOOTER_BYTES)
    f.seek(0)
    if footer[0] != 0x02:
        return
    start = int.from_bytes(footer[9:17], "little")
    n = size - len(MCAP_MAGIC) - _FOOTER_BYTES - start
    if start and n > MAX_SUMMARY_BYTES:
        raise LimitError(f"{path}: its summary section takes {n} bytes, more than vtr's limit "
                         f"of {MAX_SUMMARY_BYTES >> 20} MiB (the index of 50,000 chunks, 50 GB "
                         "of log); the file is damaged or crafted: re-record it")


_CHUNK_OPCODE = 0x06


def check_chunk_indexes(path: Path, summary: Any, f) -> None:
    """Refuse (LogError naming ``path``) an MCAP summary whose chunk indexes list a chunk twice,
    or chunks whose byte ranges overlap or pass the end of the file ``f``, or a range that is
    not the chunk record's there (its opcode and length, read from ``f``): the mcap library
    reads a chunk once per listing (each message yielded again, the chunk decompressed again)
    and reads the record where a listing points whatever length it states, and a writer lists
    each chunk of the file once, where it is. So each chunk is decompressed at most once a
    read, and all of them together at most what the file's chunks declare."""
    if summary is None:
        return
    size = os.fstat(f.fileno()).st_size
    end, last = 0, None
    for c in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        start = c.chunk_start_offset
        what = None
        if start < end or start + c.chunk_length > size:
            what = ("again" if last is not None and start == last else
                    "past the file's end" if start >= end else
                    f"overlapping the chunk at byte {last}")
        else:
            head = os.pread(f.fileno(), 9, start)
            if len(head) != 9 or head[0] != _CHUNK_OPCODE \
                    or 9 + int.from_bytes(head[1:], "little") != c.chunk_length:
                what = f"of {c.chunk_length} bytes where no chunk record of that length starts"
        if what is not None:
            raise LogError(f"{path}: its summary lists a chunk at byte {start} {what} (an MCAP "
                           "writer lists each chunk once, where it is): the summary is damaged "
                           f"or crafted; {REPAIR_FIX['mcap']}")
        end, last = start + c.chunk_length, start


class Log:
    """An MCAP log opened for reading: topics, and decoded messages of chosen topics."""

    def __init__(self, path: Path, strict: bool = False):
        budget.install()  # every chunk the mcap library decompresses: within a budget
        self.path = resolve_mcap(path)
        self.storage = "mcap"
        self.files = (self.path,)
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
                check_summary_size(self.path, f)
                try:
                    self._summary = SeekingReader(f, validate_crcs=True).get_summary()
                except _READ_ERRORS:
                    self._summary = None  # truncated: no footer; fall back to a linear scan
                check_chunk_indexes(self.path, self._summary, f)
            self.indexed = self._summary is not None
        except VtrError:
            raise
        except _READ_ERRORS:
            self._summary = None
        self._topics: list[TopicInfo] | None = None

    def topics(self) -> list[TopicInfo]:
        """Topics with their types and message counts (from the index, or by a linear scan)."""
        if self._topics is None:
            if self.indexed and self._summary.statistics is not None:
                s = self._summary
                counts = s.statistics.channel_message_counts
                self._topics = checked_topics(self.path, (
                    TopicInfo(c.topic, s.schemas[c.schema_id].name
                              if c.schema_id in s.schemas else "",
                              counts.get(cid, 0))
                    for cid, c in s.channels.items()))
            else:
                self._topics = self._scan_topics()
        return self._topics

    def _scan_topics(self) -> list[TopicInfo]:
        schemas: dict[int, str] = {}
        channels: dict[int, Channel] = {}
        counts: Counter[int] = Counter()
        with open(self.path, "rb") as f, budget.Budget(self.path, os.fstat(f.fileno()).st_size):
            try:
                for rec in StreamReader(f, skip_magic=False, validate_crcs=True).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        counts[rec.channel_id] += 1
            except LimitError:
                raise
            except _READ_ERRORS:
                pass  # what was readable is listed; reading messages will say where it broke
        return checked_topics(self.path, (TopicInfo(c.topic, schemas.get(c.schema_id, ""),
                                                    counts[cid]) for cid, c in channels.items()))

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

    def time_range_ns(self) -> tuple[int, int] | None:
        """Log times (ns) of the first and last message, from the index (None: no index)."""
        s = self._summary
        if s is not None and s.statistics is not None and s.statistics.message_count:
            return int(s.statistics.message_start_time), int(s.statistics.message_end_time)
        return None

    def messages(self, topics: Iterable[str]) -> Iterator[LogMessage]:
        """Decoded messages of ``topics`` in log-time order, streamed.

        A message whose payload does not decode is skipped and counted in :attr:`skipped`, or,
        with ``strict``, stops the read. A damaged schema, or damage to the file's framing
        (truncation, a broken chunk), is always an error saying how far reading got.
        """
        wanted = list(topics)
        n = 0
        decoders: dict[int, Any] = {}
        shaped: set[str] = set()
        with open(self.path, "rb") as f:
            spent = budget.Budget(self.path, os.fstat(f.fileno()).st_size)
            if self.indexed:  # the index gives log-time order chunk by chunk
                reader = SeekingReader(f, validate_crcs=True)
                try:  # the summary the reader goes by (it keeps it), checked first
                    check_summary_size(self.path, f)
                    check_chunk_indexes(self.path, reader.get_summary(), f)
                except VtrError:
                    raise
                except _READ_ERRORS as exc:
                    raise LogError(f"{self.path}: its summary is not readable "
                                   f"({exc.__class__.__name__}); {REPAIR_FIX['mcap']}") from None
                it = reader.iter_messages(topics=wanted, log_time_order=True)
            else:  # the library would sort the whole file in memory first: stream it
                it = _reordered(NonSeekingReader(f, validate_crcs=True).iter_messages(
                    topics=wanted, log_time_order=False))
            while True:
                try:
                    with spent:
                        schema, channel, message = next(it)
                except StopIteration:
                    return
                except VtrError:
                    raise
                except _READ_ERRORS as exc:
                    what = ("a chunk's CRC does not match its data (damaged on disk or in "
                            "transfer)" if isinstance(exc, CRCValidationError) else
                            exc.__class__.__name__)
                    raise LogError(
                        f"{self.path}: truncated or damaged after {n} readable messages of "
                        f"{listed(wanted)} ({what}); {REPAIR_FIX['mcap']}") from None
                decoded = self._decode(decoders, schema, channel, message)
                if decoded is None:
                    continue
                check_shape(self.path, channel.topic, schema.name if schema else "", decoded,
                            shaped)
                n += 1
                yield LogMessage(channel.topic, schema.name if schema else "",
                                 int(message.log_time), decoded)

    def _decode(self, decoders: dict[int, Any], schema: Schema | None, channel: Channel,
                message: Message) -> Any:
        """The decoded ROS 2 message, or None when it is corrupt and may be skipped."""
        key = schema.id if schema is not None else -1
        if key not in decoders:
            if schema is not None:
                budget.check_definition(schema.data, schema.name, self.path)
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
        check_message_size(self.path, channel.topic, message.log_time,
                           schema.name if schema is not None else "", len(message.data))
        try:
            return decoders[key](message.data)
        except _READ_ERRORS as exc:
            skip_corrupt(self, channel.topic, message.log_time, exc)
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
