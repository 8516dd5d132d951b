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
import io
import zlib
from pathlib import Path

import lz4.frame
import zstandard

from vtr_cli.errors import LimitError, quoted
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


_INSTALLED = False


def install() -> None:
    """Point the mcap library's and rosbags' decompression at :func:`decompress` (once)."""
    global _INSTALLED
    if _INSTALLED:
        return
    import mcap.stream_reader
    from rosbags.highlevel import anyreader
    from rosbags.rosbag2 import reader as rosbag2_reader
    from rosbags.rosbag2 import storage_mcap

    mcap.stream_reader.get_chunk_data_stream = _mcap_chunk_stream
    storage_mcap.DECOMPRESSORS.update({
        "lz4": lambda data, size: _chunk(size, "lz4", data),
        "zstd": lambda data, size: _chunk(size, "zstd", data)})
    rosbag2_reader.zstd = _MessageZstd(rosbag2_reader.zstd)
    anyreader.get_types_from_msg = _checked_parser(anyreader.get_types_from_msg)
    anyreader.get_types_from_idl = _checked_parser(anyreader.get_types_from_idl)
    _INSTALLED = True
