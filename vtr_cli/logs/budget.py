"""One decompression budget for every path a log's bytes are decompressed on.

A log's compressed parts (MCAP chunks, read by the mcap library or by rosbags; rosbag2 messages
compressed one by one; ROS 1 bz2 / lz4 chunks) are decompressed here and nowhere else, with a
streaming decompressor that stops at a limit, so a crafted few-KB part never allocates more than
the limit: each part at most its own limit (a chunk :data:`MAX_CHUNK_BYTES`, and never more than
the size its record declares; a message :data:`MAX_MESSAGE_OUT_BYTES`), and everything one read
of a file decompresses at most :func:`read_limit` of its size together, so that a part listed or
visited again and again (a crafted index) cannot multiply the work either.

The mcap library and rosbags decompress with their own module-level functions; :func:`install`
points those at :func:`decompress` (done once, when vtr's readers are imported). A reader runs
each step of a read inside its file's :class:`Budget` (``with budget:``), which the decompressor
charges; outside any budget only the per-part limits hold.
"""

from __future__ import annotations

import bz2
import inspect
import io
import os
import zlib
from pathlib import Path

import lz4.frame
import zstandard

from vtr_cli.errors import HookError, LimitError, quoted
from vtr_cli.logs.images import MAX_IMAGE_BYTES

# a chunk decompressed: rosbag record's hold 768 KB and MCAP writers' 1 to 4 MB, and a chunk
# holds at least one message: the largest image vtr reads (images.MAX_IMAGE_BYTES, 64 MiB) with
# room for a few smaller ones; the run itself may take 300 MB
MAX_CHUNK_BYTES = 96 * 2**20
# a message compressed on its own (rosbag2's message mode) holds one message: the largest vtr
# reads of any type (an image, images.MAX_IMAGE_BYTES, with its header)
MAX_MESSAGE_OUT_BYTES = MAX_IMAGE_BYTES + 65536
# everything one read of a file decompresses: zstd, lz4 and bz2 shrink sensor logs (images,
# point clouds, IMU) 1.5 to 5 times, and only long runs of one byte 100 times or more; at most
# 100 times the compressed size, and at least 64 MiB (one large chunk) for small files
MAX_FILE_RATIO = 100
MIN_FILE_LIMIT_BYTES = 64 * 2**20
# a message definition (its dependencies appended): the largest of ROS 2 Humble's standard
# types, visualization_msgs/msg/InteractiveMarkerUpdate, has 111 field lines (4 KB); the
# parsers take time growing with the square of the fields (60,000 took 59-80 s a read)
MAX_DEFINITION_FIELDS = 4096
MAX_DEFINITION_BYTES = 2**20
_PIECE = 4 * 2**20  # streamed out this much at a time
_ACTIVE: list[Budget] = []


def file_limit(size: int) -> int:
    """The most a compressed file of ``size`` bytes may decompress to (rosbag2's file mode)."""
    return max(MIN_FILE_LIMIT_BYTES, MAX_FILE_RATIO * size)


def read_limit(size: int) -> int:
    """The most one read of a file of ``size`` bytes may decompress, all its parts together:
    :func:`file_limit`, and at least one chunk of :data:`MAX_CHUNK_BYTES`."""
    return max(MAX_CHUNK_BYTES, file_limit(size))


class Budget:
    """What one read of a log's files (``size`` bytes on disk) may decompress, charged by
    :func:`decompress` while the budget is entered (``with budget:`` around each step of the
    read; a budget may be entered again for the next step)."""

    def __init__(self, path: Path, size: int):
        self.path = Path(path)
        self.size = int(size)
        self.limit = read_limit(self.size)
        self.used = 0

    def __enter__(self) -> Budget:
        _ACTIVE.append(self)
        return self

    def __exit__(self, *exc) -> None:
        _ACTIVE.remove(self)


def _over(what: str, cap: int, budget: Budget | None, own: int) -> LimitError:
    where = budget.path if budget is not None else "the log"
    if budget is not None and cap < own:
        why = (f"what one read of its {budget.size} bytes may decompress, all its parts "
               f"together ({MAX_FILE_RATIO} times its size, at least "
               f"{MAX_CHUNK_BYTES >> 20} MiB; {budget.used} bytes decompressed before)")
    else:
        why = f"the most {what} may hold"
    return LimitError(f"{where}: {what} decompresses to more than {cap / 2**20:.3g} MB, vtr's "
                      f"limit ({why}); the log is damaged or crafted: re-record it")


def decompress(data: bytes, codec: str, limit: int, what: str) -> bytes:
    """``data`` decompressed with ``codec`` (``zstd``, ``lz4`` or ``bz2``; ``""``: as it is),
    never past ``limit`` bytes nor the active :class:`Budget`'s rest (which it charges).
    Raises LimitError past either, ValueError when the data is damaged or ends early."""
    budget = _ACTIVE[-1] if _ACTIVE else None
    cap = min(limit, budget.limit - budget.used) if budget is not None else limit
    cap = max(cap, 0)
    if codec == "":
        out = bytes(data)
        if len(out) > cap:
            raise _over(what, cap, budget, limit)
    elif codec == "zstd":
        pieces, n = [], 0
        try:
            with zstandard.ZstdDecompressor().stream_reader(
                    io.BytesIO(data), read_across_frames=True) as z:
                while piece := z.read(min(_PIECE, cap + 1 - n)):
                    pieces.append(piece)
                    n += len(piece)
                    if n > cap:
                        raise _over(what, cap, budget, limit)
        except zstandard.ZstdError as exc:
            raise ValueError(f"{what} is not readable zstd ({exc})") from None
        out = b"".join(pieces)
    elif codec in ("lz4", "bz2"):
        d = lz4.frame.LZ4FrameDecompressor() if codec == "lz4" else bz2.BZ2Decompressor()
        try:
            out = d.decompress(data, max_length=cap + 1)
        except (RuntimeError, OSError, EOFError) as exc:
            raise ValueError(f"{what} is not readable {codec} ({exc})") from None
        if len(out) > cap:
            raise _over(what, cap, budget, limit)
        if not d.eof:
            raise ValueError(f"{what} ends early")
    else:
        raise ValueError(f"{what} has compression {quoted(codec)}; MCAP and ROS bags use "
                         "zstd, lz4 or bz2")
    if budget is not None:
        budget.used += len(out)
    return out


def check_definition(text: str | bytes, type_name: str, where: Path | None = None) -> None:
    """Refuse a message definition past :data:`MAX_DEFINITION_BYTES` or
    :data:`MAX_DEFINITION_FIELDS` field lines (blank, comment and separator lines not
    counted) before any parser reads it; ``where``: the log (default: the active budget's)."""
    where = where or (_ACTIVE[-1].path if _ACTIVE else "the log")
    if len(text) > MAX_DEFINITION_BYTES:
        raise LimitError(f"{where}: the definition of {quoted(type_name)} is {len(text)} bytes, "
                         f"more than vtr's limit of {MAX_DEFINITION_BYTES >> 20} MB; the log is "
                         "damaged or crafted: re-record it")
    lines = text.splitlines() if isinstance(text, str) else text.decode("utf-8", "replace"
                                                                         ).splitlines()
    n = sum(1 for ln in lines if (t := ln.strip()) and not t.startswith(("#", "=", "MSG:",
                                                                          "IDL:")))
    if n > MAX_DEFINITION_FIELDS:
        raise LimitError(f"{where}: the definition of {quoted(type_name)} has {n} field lines, "
                         f"more than vtr's limit of {MAX_DEFINITION_FIELDS} (the largest standard "
                         "ROS 2 message has 111 with its dependencies); the log is damaged or "
                         "crafted: re-record it")


def _checked_parser(parse):
    """rosbags' ``get_types_from_msg`` / ``get_types_from_idl``, the definition checked first."""
    def checked(text, name=None, *args, **kwargs):
        check_definition(text, name or "an IDL type")
        return parse(text, name, *args, **kwargs) if name is not None else parse(text, *args,
                                                                                  **kwargs)
    return checked


def _chunk(size: int, codec: str, data: bytes) -> bytes:
    """A chunk whose record declares ``size`` bytes decompressed: refused before any work when
    the declared size passes :data:`MAX_CHUNK_BYTES`, and never decompressed past it."""
    if size > MAX_CHUNK_BYTES:
        where = _ACTIVE[-1].path if _ACTIVE else "the log"
        raise LimitError(f"{where}: a chunk's record says it decompresses to {size} bytes, more "
                         f"than vtr's limit of {MAX_CHUNK_BYTES / 2**20:.3g} MB a chunk (the "
                         "largest image with room for smaller messages); the log is damaged or "
                         "crafted: re-record it")
    out = decompress(data, codec, size, "a chunk")
    if len(out) != size:
        raise ValueError(f"a chunk decompresses to {len(out)} bytes, its record says {size}")
    return out


def _mcap_chunk_stream(chunk, validate_crc: bool = False):
    """mcap's ``get_chunk_data_stream``, decompressing within the budget."""
    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import UnsupportedCompressionError
    from mcap.stream_reader import CRCValidationError

    if chunk.compression not in ("", "zstd", "lz4"):
        raise UnsupportedCompressionError(chunk.compression)
    data = _chunk(chunk.uncompressed_size, chunk.compression, chunk.data)
    if validate_crc and chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise CRCValidationError(expected=chunk.uncompressed_crc, actual=zlib.crc32(data),
                                 record=chunk)
    return ReadDataStream(io.BytesIO(data)), len(data)


class _MessageZstd:
    """What rosbags' rosbag2 reader calls ``zstd``: ``decompress`` of one message bounded."""

    def __init__(self, module):
        self._module = module

    def decompress(self, data: bytes) -> bytes:
        return decompress(data, "zstd", MAX_MESSAGE_OUT_BYTES, "a message compressed alone")

    def __getattr__(self, name):
        return getattr(self._module, name)


# a ROS 1 record's header: a connection's carries its topic, type, md5sum and message definition
# (at most MAX_DEFINITION_BYTES, its dependencies appended), the others a few fields of bytes
MAX_ROS1_HEADER_BYTES = MAX_DEFINITION_BYTES + 65536
# a ROS 1 connection is one topic of one publisher, and each carries a definition parsed when
# the bag opens (rosbags parses every one): a full `rosbag record -a` of a large robot has a
# few hundred; ten times that leaves room for every real bag and keeps the parsing in seconds
MAX_ROS1_CONNECTIONS = 4096


def _ros1_where(src) -> str:
    """The file a ROS 1 record is read from: the active budget's, or the handle's name."""
    if _ACTIVE:
        return str(_ACTIVE[-1].path)
    return str(getattr(src, "name", "the bag"))


def _left_in(src) -> int | None:
    """The bytes left to read in ``src`` (a file or an in-memory chunk), None if unknown."""
    try:
        if isinstance(src, io.BytesIO):
            return src.getbuffer().nbytes - src.tell()
        return os.fstat(src.fileno()).st_size - src.tell()
    except (OSError, AttributeError, ValueError, io.UnsupportedOperation):
        return None


def _ros1_read_bytes(read_bytes):
    """rosbags' ROS 1 ``read_bytes``, refusing a size beyond what the file (or the chunk) holds
    after the read position before anything is allocated (a crafted 4 GiB length was a 4 GiB
    buffer)."""
    def bounded(src, size: int) -> bytes:
        left = _left_in(src)
        if left is not None and size > left:
            from rosbags.rosbag1.reader import ReaderError

            raise ReaderError(f"a record declares {size} bytes, {left} are left")
        return read_bytes(src, size)
    return bounded


def _ros1_header_read(read):
    """rosbags' ROS 1 ``Header.read``, refusing a header longer than
    :data:`MAX_ROS1_HEADER_BYTES` before it is read and parsed."""
    def bounded(cls, src, expect=None):
        at = src.tell()
        size = int.from_bytes(src.read(4), "little")
        src.seek(at)
        if size > MAX_ROS1_HEADER_BYTES:
            raise LimitError(f"{_ros1_where(src)}: a record header of {size} bytes at byte {at}, "
                             f"more than vtr's limit of {MAX_ROS1_HEADER_BYTES} (a connection's "
                             "with the largest message definition vtr reads); the bag is damaged "
                             "or crafted: re-record it")
        header = read.__func__(cls, src, expect)
        if expect is not None and int(expect) == 3 and "conn_count" in header:  # BAGHEADER
            conns = header.get_uint32("conn_count")
            if conns > MAX_ROS1_CONNECTIONS:
                raise LimitError(
                    f"{_ros1_where(src)}: its header lists {conns} connections, more than vtr's "
                    f"limit of {MAX_ROS1_CONNECTIONS} (a connection is one topic of one "
                    "publisher: a robot's full record has a few hundred); the bag is damaged "
                    "or crafted: re-record it")
        return header
    return classmethod(bounded)


def _ros1_chunk_info_once(read):
    """rosbags' ROS 1 ``read_chunk_info``, refusing a chunk the index lists again (rosbags then
    reads that chunk's index records once per listing: a chunk listed 60 times took 60 times
    the memory, each message read 60 times; ``rosbag record`` lists each chunk once) and one
    that counts messages of more connections than the bag has, before its counts are read."""
    def read_chunk_info(self):
        from rosbags.rosbag1.reader import Header, ReaderError

        at = self.bio.tell()
        header = Header.read(self.bio)
        self.bio.seek(at)

        if "count" in header and header.get_uint32("count") > len(self.connections):
            raise ReaderError(f"a chunk's index counts messages of {header.get_uint32('count')} "
                              f"connections, the bag has {len(self.connections)}")
        info = read(self)
        seen = self.__dict__.setdefault("_vtr_chunks_listed", set())
        if (id(self.bio), info.pos) in seen:  # per opening of the file
            raise ReaderError(f"the index lists the chunk at byte {info.pos} again "
                              "(rosbag lists each chunk once)")
        seen.add((id(self.bio), info.pos))
        return info
    return read_chunk_info


def _params(f) -> tuple[str, ...] | None:
    try:
        return tuple(inspect.signature(f).parameters)
    except (TypeError, ValueError):
        return None


def _takes(owner, where: str, name: str, params: tuple[str, ...]) -> str | None:
    """None when ``owner.name`` is a function whose leading parameters are ``params`` ("" for
    any name); else what is wrong, for the refusal."""
    f = getattr(owner, name, None)
    if f is None:
        return f"{where}.{name} is missing"
    have = _params(f)
    if have is None or len(have) < len(params) or any(
            p and p != h for p, h in zip(params, have, strict=False)):
        shown = "?" if have is None else ", ".join(have)
        return (f"{where}.{name} takes ({shown}), the hook expects "
                f"({', '.join(p or '_' for p in params)})")
    return None


def _holds(mapping, where: str, keys: tuple[str, ...], params: tuple[str, ...]) -> str | None:
    """None when ``mapping`` is a dict of functions of ``params`` at each of ``keys``."""
    if not isinstance(mapping, dict):
        return f"{where} is not a dict"
    for k in keys:
        if k not in mapping:
            return f"{where} has no {k!r}"
        if params and (have := _params(mapping[k])) is not None and len(have) != len(params):
            return f"{where}[{k!r}] takes ({', '.join(have)}), the hook expects {len(params)}"
    return None


def _problems() -> list[str]:
    """What the libraries lack of what :func:`install` replaces (empty: all as expected)."""
    import mcap.stream_reader
    from rosbags.highlevel import anyreader
    from rosbags.rosbag1 import reader as ros1
    from rosbags.rosbag2 import reader as rosbag2_reader
    from rosbags.rosbag2 import storage_mcap

    checks = [
        _takes(mcap.stream_reader, "mcap.stream_reader", "get_chunk_data_stream",
               ("chunk", "validate_crc")),
        _holds(getattr(storage_mcap, "DECOMPRESSORS", None),
               "rosbags.rosbag2.storage_mcap.DECOMPRESSORS", ("lz4", "zstd"), ("", "")),
        _takes(getattr(rosbag2_reader, "zstd", None), "rosbags.rosbag2.reader.zstd",
               "decompress", ("data",)),
        _takes(anyreader, "rosbags.highlevel.anyreader", "get_types_from_msg", ("text", "name")),
        _takes(anyreader, "rosbags.highlevel.anyreader", "get_types_from_idl", ("text",)),
        _holds(getattr(ros1, "decompressors", None), "rosbags.rosbag1.reader.decompressors",
               ("bz2", "lz4"), ()),
        _takes(ros1, "rosbags.rosbag1.reader", "read_bytes", ("src", "size")),
        _takes(getattr(ros1, "Header", None), "rosbags.rosbag1.reader.Header", "read",
               ("src", "expect")),
        _takes(getattr(ros1, "Reader", None), "rosbags.rosbag1.reader.Reader",
               "read_chunk_info", ("self",)),
        None if "decompressor" in getattr(getattr(ros1, "Chunk", None), "_fields", ()) else
        "rosbags.rosbag1.reader.Chunk has no field 'decompressor'",
    ]
    return [c for c in checks if c is not None]


_INSTALLED = False


def install() -> None:
    """Point the mcap library's and rosbags' decompression and ROS 1 record reading at vtr's
    bounded versions (once; every reader calls this before it reads). Each attribute replaced
    is checked first, all before any is changed: a library version that renamed one or changed
    its parameters would read outside the budget, so reading is refused instead (HookError
    naming the versions and what is missing)."""
    global _INSTALLED
    if _INSTALLED:
        return
    if problems := _problems():
        versions = ", ".join(f"{lib} {_version(lib)}" for lib in ("mcap", "rosbags"))
        raise HookError(
            f"vtr cannot read logs with {versions}: its decompression and size budget replaces "
            f"parts of these libraries, and {'; '.join(problems)}; install the versions vtr "
            f"was made for ({TESTED_WITH}) or a vtr made for these")
    import mcap.stream_reader
    from rosbags.highlevel import anyreader
    from rosbags.rosbag1 import reader as ros1
    from rosbags.rosbag2 import reader as rosbag2_reader
    from rosbags.rosbag2 import storage_mcap

    mcap.stream_reader.get_chunk_data_stream = _mcap_chunk_stream
    storage_mcap.DECOMPRESSORS.update({
        "lz4": lambda data, size: _chunk(size, "lz4", data),
        "zstd": lambda data, size: _chunk(size, "zstd", data)})
    rosbag2_reader.zstd = _MessageZstd(rosbag2_reader.zstd)
    anyreader.get_types_from_msg = _checked_parser(anyreader.get_types_from_msg)
    anyreader.get_types_from_idl = _checked_parser(anyreader.get_types_from_idl)
    ros1.read_bytes = _ros1_read_bytes(ros1.read_bytes)
    ros1.Header.read = _ros1_header_read(ros1.Header.read)
    ros1.Reader.read_chunk_info = _ros1_chunk_info_once(ros1.Reader.read_chunk_info)
    _INSTALLED = True


TESTED_WITH = "mcap 1.6.0, rosbags 0.11.9"


def _version(lib: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(lib)
    except PackageNotFoundError:
        return "(version unknown)"
