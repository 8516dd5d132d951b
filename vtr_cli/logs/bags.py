"""Reading ROS 1 bags and rosbag2 sqlite3 files with rosbags, and split bags as one log.

`rosbags <https://gitlab.com/ternaris/rosbags>`_ (pure Python) reads ROS 1 bags (also with bz2 or
lz4 chunks) and sqlite3 storage, and decodes their messages into dataclasses that read like the
mcap-ros2 decoder's objects: ``header.stamp.sec`` / ``nanosec`` (ROS 1 ``time`` comes normalized
so), ``data`` as a byte array, ``encoding``, ... ROS 1 types whose fields ROS 2 renamed
(CameraInfo's ``D K R P`` became ``d k r p``) are migrated to their ROS 2 Humble definition
with rosbags' own converter, so the rest of vtr reads one shape. Both readers here have the
interface of :class:`vtr_cli.logs.reader.Log`; :func:`vtr_cli.logs.reader.open_log` picks one.
"""

from __future__ import annotations

import atexit
import heapq
import io
import os
import shutil
import tempfile
import weakref
from collections import Counter, deque
from collections.abc import Iterable, Iterator
from contextlib import suppress
from pathlib import Path
from typing import Any

import yaml
import zstandard
from rosbags.convert.converter import migrate_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Nodetype
from rosbags.rosbag1 import reader as ros1_reader

from vtr_cli.errors import LimitError, LogError, VtrError, listed, quoted
from vtr_cli.logs import budget
from vtr_cli.logs.base import (
    REPAIR_FIX,
    LogMessage,
    TopicInfo,
    check_message_size,
    check_shape,
    checked_topics,
    ros2_types,
    skip_corrupt,
)
from vtr_cli.logs.budget import MAX_CHUNK_BYTES, MAX_FILE_RATIO, MIN_FILE_LIMIT_BYTES
from vtr_cli.store.atomic import remove_dead_temps, temp_prefix

# the types of sqlite3 bags that carry no definitions (ROS 2 Humble writes none), and the shape
# ROS 1 messages are migrated to
ROS2_TYPES = ros2_types()
# what is decompressed is kept in the run's temp space for later passes (a repeat reads its
# images, /odom, /cmd_vel and the ground truth in passes of their own), so a log is decompressed
# once a run: kept while the temp file system has this much free beyond it, and, per file, up
# to the file's own bound (MAX_FILE_RATIO times its size); beyond that a pass decompresses again
SPILL_FREE_BYTES = 2**30
# split parts read at once: a split bag's parts follow one another, two overlapping where one
# hands over to the next; each holds a decompressed chunk (MAX_CHUNK_BYTES), so more at once
# would multiply the memory a read takes
MAX_OPEN_PARTS = 2
# untrusted bytes: rosbags and the sqlite and decompression layers under it raise almost anything
_READ_ERRORS = (Exception,)
_URI_CHARS = "%?#"  # what a sqlite file: URI reads as other than a path
_KIND = {"ros1": "ROS 1 bag", "sqlite3": "rosbag2 sqlite3 file", "mcap": "rosbag2 MCAP file"}
_SUFFIX = {"ros1": ".bag", "sqlite3": ".db3", "mcap": ".mcap"}


def _reason(exc: BaseException) -> str:
    """An exception as a short phrase for a one-line error (its class and first line)."""
    text = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else ""
    return f"{exc.__class__.__name__}: {text}" if text else exc.__class__.__name__


def _file_id(path: Path) -> tuple[int, int, int, int]:
    """What tells one file from another and from itself changed: device, inode, size, mtime."""
    st = os.stat(path)
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns


_file_limit = budget.file_limit


class _Scratch:
    """The run's temp space for what a log decompresses to, so that a log read in several passes
    (or opened again: the repeat's ground truth) is decompressed once a run.

    ROS 1 chunks (bz2, lz4) go to one unlinked temporary file, which the system frees when the
    process ends, killed or not; a rosbag2 folder compressed by file becomes a folder of its
    decompressed files (rosbags needs them by name) under one ``.tmp-vtr-run-PID-*`` folder,
    removed at exit, or by a later run once this process is gone. Keyed by each file's
    :func:`_file_id`, so a log changed since is decompressed again."""

    def __init__(self):
        self._chunks = None  # the spill file of ROS 1 chunks, made when first needed
        self._end = 0
        self._where: dict[tuple, tuple[int, int]] = {}  # (file id, chunk pos) -> (offset, n)
        self._kept: Counter[tuple] = Counter()  # bytes kept per file id
        self._dir: Path | None = None
        self._folders: dict[tuple, Path] = {}

    def clear(self) -> None:
        """Forget and free what was kept: the next read decompresses again (what a benchmark
        of a first read times)."""
        if self._chunks is not None:
            self._chunks.close()
        for folder in self._folders.values():
            shutil.rmtree(folder, ignore_errors=True)
        self._chunks, self._end = None, 0
        self._where.clear()
        self._kept.clear()
        self._folders.clear()

    def _room(self, fd: int, n: int) -> bool:
        st = os.fstatvfs(fd)
        return st.f_bavail * st.f_frsize - n >= SPILL_FREE_BYTES

    def chunk(self, key: tuple) -> bytes | None:
        """A ROS 1 chunk decompressed earlier in the run, or None."""
        if (hit := self._where.get(key)) is None:
            return None
        offset, n = hit
        parts = []
        while n:
            parts.append(os.pread(self._chunks.fileno(), n, offset))
            if not parts[-1]:
                return None  # the spill file is shorter than it was written: decompress again
            offset, n = offset + len(parts[-1]), n - len(parts[-1])
        return b"".join(parts)

    def keep_chunk(self, key: tuple, data: bytes) -> None:
        """Keep a decompressed chunk of the file ``key[0]`` for later passes, room allowing: up
        to :data:`MAX_FILE_RATIO` times the file's size (not the refusal's 64 MiB at least,
        which every tiny part of a crafted split bag would take)."""
        if self._kept[key[0]] + len(data) > MAX_FILE_RATIO * key[0][2]:
            return
        try:
            if self._chunks is None:
                self._chunks = tempfile.TemporaryFile(prefix="vtr-chunks-")
            fd = self._chunks.fileno()
            if not self._room(fd, len(data)):
                return
            view, at = memoryview(data), self._end
            while view:
                n = os.pwrite(fd, view, at)
                view, at = view[n:], at + n
        except OSError:  # no room after all (or no file): later passes decompress again
            return
        self._where[key] = (self._end, len(data))
        self._end += len(data)
        self._kept[key[0]] += len(data)

    def _run_dir(self) -> Path:
        if self._dir is None:
            tmp = Path(tempfile.gettempdir())
            remove_dead_temps(tmp, "vtr-run")  # a killed run's
            self._dir = Path(tempfile.mkdtemp(prefix=temp_prefix("vtr-run"), dir=tmp))
            atexit.register(shutil.rmtree, self._dir, True)
        return self._dir

    def sqlite_name(self, path: Path) -> Path:
        """``path`` (a .db3 file or a rosbag2 folder) under a name sqlite reads as a path:
        rosbags opens a database by a ``file:`` URI made of the path as it is, so ``%31``
        reads as ``1`` and ``#`` or ``?`` end the path; such a path is given as a link of
        a plain name in the run's temp space (a folder: a folder of links to its entries)."""
        if not any(c in str(path) for c in _URI_CHARS):
            return path
        out = Path(tempfile.mkdtemp(dir=self._run_dir()))
        target = Path(os.path.abspath(path))
        if path.is_dir():
            (out / "bag").mkdir()
            for entry in target.iterdir():
                (out / "bag" / entry.name).symlink_to(entry)
            return out / "bag"
        (out / f"bag{path.suffix}").symlink_to(target)
        return out / f"bag{path.suffix}"

    def folder(self, meta: Path, files: tuple[Path, ...]) -> Path:
        """A rosbag2 folder compressed by file (its ``metadata.yaml`` and ``files``, checked),
        decompressed once a run: a folder of the decompressed files and a metadata.yaml that
        says they are not compressed, which rosbags then reads as it is. Each file is bounded
        while it is written (:func:`check_file_compressed`), and all of them together."""
        key = tuple(_file_id(f) for f in (meta, *files))
        if key in self._folders:
            return self._folders[key]
        out = Path(tempfile.mkdtemp(dir=self._run_dir()))
        try:
            # all are decompressed at once: together bounded as one file of their total size
            # (each alone may take MIN_FILE_LIMIT_BYTES, however small: a folder of many
            # tiny parts would take that many times it)
            names, left = [], _file_limit(sum(f.stat().st_size for f in files))
            for i, f in enumerate(files):
                names.append(f"{i}_{f.stem if f.suffix == '.zstd' else f.name}")
                own = _file_limit(f.stat().st_size)
                left -= check_file_compressed(
                    f, out / names[-1], min(own, left),
                    "" if own <= left else f" for the {len(files)} files of {meta.parent} "
                    "together, less the files before it")
            info = yaml.safe_load(meta.read_text(encoding="utf-8"))
            bag = info["rosbag2_bagfile_information"]
            bag.update(compression_mode="", compression_format="", relative_file_paths=names)
            entries = bag.get("files")  # crafted: not a list (rosbags then refuses it)
            for entry, name in zip(entries if isinstance(entries, list) else [], names,
                                   strict=False):
                if isinstance(entry, dict):
                    entry["path"] = name
            (out / "metadata.yaml").write_text(yaml.safe_dump(info), encoding="utf-8")
        except BaseException:
            shutil.rmtree(out, ignore_errors=True)
            raise
        self._folders[key] = out
        return out


SCRATCH = _Scratch()


def _bounded(decompressor, key: tuple | None = None):
    """A ROS 1 chunk decompressor within the read's :class:`~vtr_cli.logs.budget.Budget`,
    stopping at :data:`MAX_CHUNK_BYTES` (rosbags' own decompresses a chunk whole, however
    large); with ``key`` (file id, chunk position) the chunk is decompressed once a run
    (:data:`SCRATCH`), and one kept is not charged again."""
    codec = {ros1_reader.decompressors["bz2"]: "bz2",
             ros1_reader.decompressors["lz4"]: "lz4"}.get(decompressor)
    if codec is None:  # not compressed: the chunk is what the file holds
        return decompressor

    def decompress(data: bytes) -> bytes:
        if key is not None and (out := SCRATCH.chunk(key)) is not None:
            if len(out) > budget.MAX_CHUNK_BYTES:  # kept when the limit was higher
                return budget.decompress(out, "", budget.MAX_CHUNK_BYTES, "a chunk")
            return out
        out = budget.decompress(data, codec, budget.MAX_CHUNK_BYTES, "a chunk")
        if key is not None:
            SCRATCH.keep_chunk(key, out)
        return out

    return decompress


def check_file_compressed(file: Path, out: Path | None = None, limit: int | None = None,
                          whose: str = "") -> int:
    """Refuse a zstd-compressed bag file whose decompressed size passes ``limit`` (None:
    :data:`MAX_FILE_RATIO` times its own, or :data:`MIN_FILE_LIMIT_BYTES`; ``whose`` says
    whose limit it is when another); decompressed in pieces, written to ``out`` (when given)
    as they come, nothing kept in memory. Returns the bytes it decompresses to."""
    limit = _file_limit(file.stat().st_size) if limit is None else limit
    n = 0
    try:
        with open(file, "rb") as f, \
                zstandard.ZstdDecompressor().stream_reader(f, read_across_frames=True) as z, \
                (open(out, "wb") if out is not None else io.BytesIO()) as sink:
            while piece := z.read(2**20):
                n += len(piece)
                if n > limit:
                    raise LimitError(
                        f"{file}: decompresses to more than {limit} bytes, vtr's limit{whose} ("
                        f"{MAX_FILE_RATIO} times the compressed size, at least "
                        f"{MIN_FILE_LIMIT_BYTES} bytes: zstd shrinks sensor logs 1.5 to 5 "
                        "times); the file is damaged or crafted")
                if out is not None:
                    try:
                        sink.write(piece)
                    except OSError as exc:
                        raise LogError(
                            f"{file}: cannot decompress it to {out} ({exc.strerror or exc}); "
                            "free space there, or set TMPDIR to a folder on a larger "
                            "disk") from None
    except zstandard.ZstdError as exc:
        raise LogError(f"{file}: not a readable zstd-compressed bag file "
                       f"({_reason(exc)}); {REPAIR_FIX['mcap']}") from None
    return n


def _refuse_write_ahead_log(db: Path) -> None:
    """Refuse a .db3 with a write-ahead log beside it: what a recorder in WAL mode (rosbag2's
    resilient preset) wrote last is there, not yet in the database, and rosbags reads the
    database alone (opened immutable, which never writes beside a user's bag)."""
    wal = Path(f"{db}-wal")
    with suppress(OSError):
        if wal.stat().st_size > 0:
            raise LogError(
                f"{wal}: a write-ahead log of {wal.stat().st_size} bytes beside {db.name} (a "
                "recorder in WAL mode was killed, or is still recording): its messages are not "
                "in the database yet; copy both files elsewhere, run `sqlite3 COPY.db3 'PRAGMA "
                "wal_checkpoint(TRUNCATE)'` on the copy and give the copy")


def _check_cells(log: BagLog, topic: str, n: int, t: object, raw: object) -> None:
    """Refuse a message whose stored time or data is not what a bag holds (a sqlite3 cell may
    hold any type: NULL, text, a real): a log time in ns from 0 to 2^63 - 1 and bytes."""
    if type(t) is not int or not 0 <= t < 2**63:
        bad = f"log time {quoted(t)} (a {type(t).__name__})"
    elif not isinstance(raw, (bytes, bytearray, memoryview)):
        bad = f"data of type {type(raw).__name__}"
    else:
        return
    raise LogError(f"{log.path}: {quoted(topic)} message {n + 1} (after {n} readable) has {bad}; "
                   "a bag stores a log time of 0 to 2^63 - 1 ns and bytes: the file is damaged "
                   f"or crafted; {REPAIR_FIX[log.storage]}")


def _close_quietly(reader: AnyReader) -> None:
    with suppress(*_READ_ERRORS):
        reader.close()


def _renamed(store, typename: str) -> bool:
    """Whether a ROS 1 type lacks a field of its ROS 2 definition, here or in a nested type."""
    if typename not in ROS2_TYPES.fielddefs or typename not in store.fielddefs:
        return False
    ros1 = dict(store.fielddefs[typename][1])
    for name, (node, spec) in ROS2_TYPES.fielddefs[typename][1]:
        if name not in ros1:
            return True
        if node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            node, spec = spec[0]
        if node == Nodetype.NAME and _renamed(store, spec):
            return True
    return False


class _Topics:
    """What every reader derives from its topics and time range."""

    def topic_type(self, topic: str) -> str | None:
        return next((t.type for t in self.topics() if t.name == topic), None)

    def duration_ns(self) -> int:
        r = self.time_range_ns()
        return r[1] - r[0] if r else 0


class BagLog(_Topics):
    """A ROS 1 bag or a rosbag2 sqlite3 file opened for reading with rosbags; or a zstd-compressed
    rosbag2 folder (``files``: the ones its metadata.yaml lists, already checked), whose files
    rosbags reads in order, decompressing each message; one compressed by file is read from
    ``read_from``, its decompressed copy (:meth:`_Scratch.folder`). ROS 1 chunks are
    decompressed once a run (:data:`SCRATCH`)."""

    def __init__(self, path: Path, storage: str, strict: bool = False,
                 files: tuple[Path, ...] | None = None, read_from: Path | None = None):
        budget.install()  # every chunk and record rosbags reads: within a budget
        self.path = Path(path)
        self.storage = storage
        self.files = tuple(files) if files else (self.path,)
        self.strict = strict
        self.skipped = 0  # messages that could not be decoded and were left out (not strict)
        self.indexed = True  # rosbags reads only indexed bags: an unindexed one does not open
        if not files and self.path.suffix != _SUFFIX[storage]:  # rosbags reads by the suffix
            named = f"named {self.path.suffix}" if self.path.suffix else "without a suffix"
            raise LogError(f"{self.path}: a {_KIND[storage]} {named}; rename it to "
                           f"{self.path.stem}{_SUFFIX[storage]}")
        # opened once (reading a ROS 1 bag's index, or parsing a bag's message definitions,
        # is most of the cost of a short read) and closed with this object
        if storage == "sqlite3":
            for f in self.files:
                _refuse_write_ahead_log(f)
            read_from = read_from or SCRATCH.sqlite_name(self.path)
        r = None
        try:
            self._reader = r = AnyReader([read_from or self.path], default_typestore=ROS2_TYPES)
            with budget.Budget(self.path, sum(os.stat(f).st_size for f in self.files)):
                r.open()  # its message definitions checked before they are parsed
            self._close = weakref.finalize(self, _close_quietly, r)
            # counts and times: from the bag's index, or a compressed bag's metadata.yaml
            topics = [TopicInfo(name, str(t.msgtype or ""), int(t.msgcount))
                      for name, t in r.topics.items()]
            # rosbags' end time is one past the last message
            self._range = (int(r.start_time), int(r.end_time) - 1) if r.message_count else None
        except VtrError:
            if r is not None:
                _close_quietly(r)
            raise
        except _READ_ERRORS as exc:
            if r is not None:
                _close_quietly(r)
            what = f"zstd-compressed rosbag2 {storage} bag" if files else _KIND[storage]
            raise LogError(f"{self.path}: not a readable {what}, or truncated "
                           f"({_reason(exc)}); {REPAIR_FIX[self.storage]}") from None
        self._topics = checked_topics(self.path, topics)
        for sub in r.readers:
            if chunks := getattr(sub, "chunks", None):  # ROS 1 only
                file = _file_id(sub.path)
                for pos, chunk in chunks.items():
                    chunks[pos] = chunk._replace(decompressor=_bounded(chunk.decompressor,
                                                                       (file, pos)))

    def _free_chunks(self) -> None:
        """Drop the decompressed chunk rosbags keeps after a read (ROS 1: up to
        :data:`MAX_CHUNK_BYTES`), so that a split bag's parts read one after another do not
        each hold one."""
        for sub in self._reader.readers:
            if hasattr(sub, "current_chunk"):
                sub.current_chunk = (-1, io.BytesIO())

    def close(self) -> None:
        """Close the bag's file (also done when this object is collected)."""
        self._close()

    @property
    def typestore(self):
        """The bag's message types (rosbags), from its own definitions or ROS 2 Humble's."""
        return self._reader.typestore

    def topics(self) -> list[TopicInfo]:
        """Topics with their types and message counts (from the bag's index)."""
        return self._topics

    def metadata(self) -> dict[str, dict[str, str]]:
        """MCAP-style metadata records: bags have none."""
        return {}

    def time_range_ns(self) -> tuple[int, int] | None:
        """Log times (ns) of the first and last message (None: the bag holds none)."""
        return self._range

    def messages(self, topics: Iterable[str]) -> Iterator[LogMessage]:
        """Decoded messages of ``topics`` in log-time order, streamed (a chunk or a database
        page at a time). Corrupt messages are skipped and counted, or with ``strict`` stop the
        read; damage to the file's framing is always an error saying how far reading got."""
        wanted = list(topics)
        n = 0
        r = self._reader
        conns = [c for c in r.connections if c.topic in wanted]
        if not conns:  # rosbags reads every topic when given none
            return
        migrate: dict[str, bool] = {}
        cache: dict[str, object] = {}
        shaped: set[str] = set()
        it = r.messages(connections=conns)
        spent = budget.Budget(self.path, sum(os.stat(f).st_size for f in self.files))
        while True:
            try:
                with spent:
                    conn, t, raw = next(it)
            except StopIteration:
                self._free_chunks()
                return
            except VtrError:
                raise
            except _READ_ERRORS as exc:
                raise LogError(
                    f"{self.path}: truncated or damaged after {n} readable messages of "
                    f"{listed(wanted)} ({_reason(exc)}); {REPAIR_FIX[self.storage]}") from None
            _check_cells(self, conn.topic, n, t, raw)
            check_message_size(self.path, conn.topic, t, conn.msgtype, len(raw))
            try:
                msg: Any = r.deserialize(raw, conn.msgtype)
                if not r.is2:
                    if conn.msgtype not in migrate:
                        migrate[conn.msgtype] = _renamed(r.typestore, conn.msgtype)
                    if migrate[conn.msgtype]:
                        msg = migrate_message(r.typestore, ROS2_TYPES, conn.msgtype, conn.msgtype,
                                              cache, msg)
            except _READ_ERRORS as exc:
                skip_corrupt(self, conn.topic, t, exc)
                continue
            check_shape(self.path, conn.topic, conn.msgtype, msg, shaped)
            n += 1
            yield LogMessage(conn.topic, conn.msgtype, int(t), msg)


class SplitLog(_Topics):
    """A split bag: its files (each read by :class:`~vtr_cli.logs.reader.Log` or
    :class:`BagLog`) read as one log, messages merged in log-time order (ties in the order
    metadata.yaml lists the files). An error names the file it is in."""

    def __init__(self, path: Path, storage: str, parts: list, strict: bool = False):
        self.path = Path(path)
        self.storage = storage
        self.parts = parts
        self.files = tuple(f for p in parts for f in p.files)
        self.strict = strict
        self.indexed = all(p.indexed for p in parts)
        types: dict[str, str] = {}
        counts: Counter[str] = Counter()
        spans: dict[tuple, object] = {}
        for part in parts:
            # a part again (a copy of a file): the same time range and message count
            span = (part.time_range_ns(), sum(t.count for t in part.topics()))
            if span[0] is not None and (twin := spans.setdefault(span, part)) is not part:
                raise LogError(f"{part.path}: the same messages as {twin.path} (log times "
                               f"{span[0][0]} to {span[0][1]} ns, {span[1]} messages); a copy "
                               "is not a part of a split bag: remove it")
            for t in part.topics():
                if types.setdefault(t.name, t.type) != t.type:
                    raise LogError(f"{part.path}: {t.name} is {t.type}, in the bag's other files "
                                   f"{types[t.name]}; these files are not one split bag")
                counts[t.name] += t.count
        self._topics = sorted(TopicInfo(n, ty, counts[n]) for n, ty in types.items())
        self._check_overlap()

    @property
    def skipped(self) -> int:
        return sum(p.skipped for p in self.parts)

    def topics(self) -> list[TopicInfo]:
        return self._topics

    def metadata(self) -> dict[str, dict[str, str]]:
        """The files' metadata records; a name in several files: the first file's."""
        merged: dict[str, dict[str, str]] = {}
        for part in reversed(self.parts):
            merged.update(part.metadata())
        return merged

    def time_range_ns(self) -> tuple[int, int] | None:
        ranges = [r for p in self.parts if (r := p.time_range_ns()) is not None]
        return (min(r[0] for r in ranges), max(r[1] for r in ranges)) if ranges else None

    def messages(self, topics: Iterable[str]) -> Iterator[LogMessage]:
        """Decoded messages of ``topics`` of all files in log-time order, streamed (ties in
        metadata.yaml's order). A part is opened when the merge reaches its first log time and
        dropped when read, so only the parts overlapping at that time (at most
        :data:`MAX_OPEN_PARTS`) hold a chunk in memory."""
        wanted = list(topics)
        pending = deque(self._by_start())
        heap: list[tuple[int, int, LogMessage, Iterator[LogMessage]]] = []
        while pending or heap:
            while pending and (not heap or pending[0][0][0] <= heap[0][0]):
                (start, _), i, part = pending.popleft()
                if len(heap) >= MAX_OPEN_PARTS:  # a part's messages outside its time range
                    self._refuse([self.parts[j] for j in sorted([e[1] for e in heap] + [i])],
                                 start)
                it = part.messages(wanted)
                if (first := next(it, None)) is not None:
                    heapq.heappush(heap, (first.log_time_ns, i, first, it))
            if not heap:  # the last parts hold none of these topics
                break
            _, i, msg, it = heapq.heappop(heap)
            yield msg
            if (nxt := next(it, None)) is not None:
                heapq.heappush(heap, (nxt.log_time_ns, i, nxt, it))

    def _by_start(self) -> list[tuple[tuple[int, int], int, Any]]:
        """(time range, index, part) of the parts with messages, by start time then index."""
        timed = [(r, i, p) for i, p in enumerate(self.parts) if (r := p.time_range_ns())]
        return sorted(timed, key=lambda x: (x[0][0], x[1]))

    def _check_overlap(self) -> None:
        """Refuse more than :data:`MAX_OPEN_PARTS` parts whose time ranges overlap at one time
        (a range touching the next one's start counts), before anything is read."""
        open_ends: list[tuple[int, int, Any]] = []  # (end, index, part) of the parts open
        for (start, end), i, part in self._by_start():
            while open_ends and open_ends[0][0] < start:
                heapq.heappop(open_ends)
            heapq.heappush(open_ends, (end, i, part))
            if len(open_ends) > MAX_OPEN_PARTS:
                self._refuse([p for _, _, p in sorted(open_ends, key=lambda x: x[1])], start)

    def _refuse(self, parts: list, at_ns: int) -> None:
        names = [p.path.name for p in parts]
        raise LimitError(
            f"{self.path}: parts {', '.join(names[:-1])} and {names[-1]} overlap in log time "
            f"(at {at_ns} ns); a split bag's parts follow one another and vtr reads at most "
            f"{MAX_OPEN_PARTS} at once (each may hold a {MAX_CHUNK_BYTES >> 20} MB chunk): "
            "these files are not one split bag, give them one at a time")
