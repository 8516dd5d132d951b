"""Keyframes of a map: per vertex, feature positions, ORB descriptors, pyramid levels, sizes,
responses and 3D landmarks.

Stored in blocks of ``BLOCK_SIZE`` consecutive vertices (``keyframes/block_NNNNNN.npz``) so that
repeat loads only the blocks near the robot: the memory a map needs does not grow with its
length. Landmarks are in the vertex frame (base_link at the vertex, REP 103). Version 2 adds
each feature's level, size and response (what scale-aware gating and weights need); version 1
blocks still read, as level 0, size 31 px (ORB's patch) and response 0.
"""

from __future__ import annotations

import math
import os
import stat
import zipfile
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from vtr_cli import validation as sc
from vtr_cli.errors import MapFormatError
from vtr_cli.model.camera import MAX_OFFSET_PX
from vtr_cli.model.keyframe import FEATURE_ARRAYS, V1_SIZE_PX, Keyframe
from vtr_cli.store.regular import open_regular

KEYFRAMES_FORMAT = "vtr-keyframes"
KEYFRAMES_VERSION = 2
KEYFRAMES_DIR = "keyframes"
BLOCK_SIZE = 64
MAX_BLOCK_SIZE = 1 << 20  # a block of more vertices than this is not one vtr wrote
CACHE_BLOCKS = 8
# a keyframe (a teach vertex's or an experience's) of more features than this is not one vtr
# wrote: teach and repeat keep at most 4,000 a frame (vision.features, since the first map
# format); so the CACHE_BLOCKS blocks a reader keeps take at most 127 MB, a crafted map's too
MAX_FEATURES = 4_000
FEATURE_BYTES = sum(np.dtype(t).itemsize * max(w, 1) for t, w in FEATURE_ARRAYS.values())
# what a member of a block takes beyond its array's data: its zip and .npy headers, a scalar
MEMBER_BYTES = 4096
# the members of a keyframe block besides the arrays of FEATURE_ARRAYS
_HEADER_MEMBERS = ("format", "version", "map_id", "first_vertex", "offsets")


# the kind of map.json's ``camera.disparity_offset_px`` and ``keyframes.disparity_offset_px``: a
# number (px) within the VO's bound, ``model.camera.MAX_OFFSET_PX``, which the error message names
DISPARITY_OFFSET = sc.satisfying(
    sc.number, f"a number within +-{MAX_OFFSET_PX:g} px (what the VO estimates)",
    lambda v: abs(v) <= MAX_OFFSET_PX)


# map.json's description of the store (KeyframeWriter.close, and teach's keypoint_placement
# and disparity_offset_px: the offset the stored depths were triangulated with, 0 from teach,
# which stores raw depths; the map reads them at camera.disparity_offset_px)
DESCRIPTION_FIELDS = {"format": sc.text, "version": sc.integer, "block_size": sc.integer,
                      "detector": sc.text, "descriptor_bytes": sc.count, "frame": sc.text,
                      "count": sc.count, "keypoint_placement": sc.text,
                      "disparity_offset_px": DISPARITY_OFFSET}


def dtype_text(dtype) -> str:
    """A NumPy dtype for a message that tells byte orders apart: ``float32``, or
    ``big-endian float32 ('>f4')`` (``.name`` says float32 for both)."""
    dt = np.dtype(dtype)
    if dt.isnative or dt.byteorder == "|":
        return dt.name
    order = "big" if dt.byteorder == ">" else "little"
    return f"{order}-endian {dt.name} ({dt.str!r})"


def block_name(block: int) -> str:
    return f"block_{block:06d}.npz"


def check_regular(f: Path, fix: str) -> Path:
    """``f``, refused (MapFormatError ending in ``fix``) unless it is a regular file: a link
    leads out of the map, and a FIFO would block its reader forever."""
    try:
        mode = os.lstat(f).st_mode
    except FileNotFoundError:
        raise MapFormatError(f"{f}: missing; {fix}") from None
    if stat.S_ISLNK(mode):
        raise MapFormatError(f"{f}: a symbolic link; vtr follows no links in a map")
    if not stat.S_ISREG(mode):
        raise MapFormatError(f"{f}: not a regular file; {fix}")
    return f


def load_block(f: Path, data_bytes: int, members: int, too_big: str, missing: str,
               damaged: str) -> dict[str, np.ndarray]:
    """The arrays of the ``.npz`` block ``f``, refused (MapFormatError ``f: too_big``) when it
    holds more than ``data_bytes`` of array data (what its content may take) in its ``members``
    members, each allowed :data:`MEMBER_BYTES` of headers: first its size on disk (before
    ZipFile parses a central directory of perhaps a million members), then the sizes its
    members declare, which is what reading them takes (a few KB of deflated zeros may declare
    gigabytes). A missing or damaged block is a MapFormatError ending in ``missing`` /
    ``damaged`` (the fix)."""
    allowed = data_bytes + MEMBER_BYTES * members
    fh = open_regular(f, "block", 2**62, MapFormatError, missing=f"missing; {missing}")
    try:
        with fh:  # the file checked is the file read (a FIFO swapped in is never opened)
            if os.fstat(fh.fileno()).st_size > allowed:
                raise MapFormatError(f"{f}: {too_big}")
            with zipfile.ZipFile(fh) as z:
                if sum(i.file_size for i in z.infolist()) > allowed:
                    raise MapFormatError(f"{f}: {too_big}")
            fh.seek(0)
            with np.load(fh, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
    except MapFormatError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged zip raises many kinds of error
        raise MapFormatError(f"{f}: damaged ({exc.__class__.__name__}); {damaged}") from None


class StoredArrays:
    """The arrays of an uncompressed ``.npz`` block (what ``np.savez`` writes), each read by
    rows where it lies in the file, so that reading one keyframe of a block takes that
    keyframe's memory, not the block's.

    Opened, every member is checked before any data is read: a known name (the nearest one
    named), stored uncompressed (a deflated member cannot be read by rows: vtr never writes
    one), its size at most what ``limits[name]`` allows (the bytes its data may take, from
    what the block's index states) plus :data:`MEMBER_BYTES` of headers, its ``.npy`` header
    a C-ordered array of plain numbers whose data fills the member exactly. Raises
    MapFormatError naming ``f`` and ending in ``fix``.
    """

    def __init__(self, f: Path, limits: dict[str, int], fix: str, too_big: str):
        self.path, self.fix = f, fix
        total = sum(limits.values()) + MEMBER_BYTES * len(limits)
        self._fh = open_regular(f, "block", 2**62, MapFormatError, missing=f"missing; {fix}")
        try:
            if os.fstat(self._fh.fileno()).st_size > total:
                raise MapFormatError(f"{f}: {too_big}")
            self.members = self._index(limits, too_big)
        except BaseException:
            self._fh.close()
            raise

    def _bad(self, what: str) -> MapFormatError:
        return MapFormatError(f"{self.path}: {what}; {self.fix}")

    def _index(self, limits: dict[str, int], too_big: str) -> dict[str, tuple]:
        fh = self._fh
        try:
            with zipfile.ZipFile(fh) as z:
                infos = z.infolist()
        except Exception as exc:  # noqa: BLE001 - a damaged zip raises many kinds of error
            raise self._bad(f"damaged ({exc.__class__.__name__})") from None
        members = {}
        for info in infos:
            name = info.filename.removesuffix(".npy")
            if name in members:  # which of two a reader takes is the zip library's choice
                raise self._bad(f"damaged (the member {name} is listed twice)")
            if name not in limits:
                raise self._bad(f"unknown array {name!r} (did you mean "
                                f"{sc.nearest(name, tuple(limits))!r}?)")
            if info.compress_type != zipfile.ZIP_STORED or info.compress_size != info.file_size:
                raise self._bad(f"{name} is stored compressed; vtr writes its blocks "
                                "uncompressed (read a keyframe at a time)")
            if info.file_size > limits[name] + MEMBER_BYTES:
                raise MapFormatError(f"{self.path}: {too_big}")
            fh.seek(info.header_offset)
            local = fh.read(30)  # the zip local header: its name and extra field follow
            if len(local) != 30 or local[:4] != b"PK\x03\x04":
                raise self._bad(f"damaged (the member {name} is not where the zip says)")
            start = info.header_offset + 30 + int.from_bytes(local[26:28], "little") \
                + int.from_bytes(local[28:30], "little")
            fh.seek(start)
            try:
                version = np.lib.format.read_magic(fh)
                read = {(1, 0): np.lib.format.read_array_header_1_0,
                        (2, 0): np.lib.format.read_array_header_2_0}[version]
                shape, fortran, dtype = read(fh)
            except Exception as exc:  # noqa: BLE001 - a crafted header: many kinds of error
                raise self._bad(f"{name} is not a NumPy array ({exc.__class__.__name__})"
                                ) from None
            data = fh.tell()
            nbytes = math.prod(shape) * dtype.itemsize  # Python ints: a header's any size
            if fortran or dtype.hasobject or dtype.itemsize == 0 \
                    or data - start + nbytes != info.file_size:
                raise self._bad(f"{name} is not a C-ordered array of numbers filling its member")
            members[name] = (np.dtype(dtype), tuple(shape), data)
        return members

    def __contains__(self, name: str) -> bool:
        return name in self.members

    def dtype(self, name: str) -> np.dtype:
        return self.members[name][0]

    def shape(self, name: str) -> tuple[int, ...]:
        return self.members[name][1]

    def rows(self, name: str, a: int, b: int) -> np.ndarray:
        """Rows ``a`` .. ``b - 1`` of array ``name`` (the whole of a scalar: 0, 1), read from
        the file now (writable)."""
        dtype, shape, data = self.members[name]
        row = math.prod(shape[1:]) * dtype.itemsize
        n = (b - a) * row
        buf = bytearray(os.pread(self._fh.fileno(), n, data + a * row)) if n else bytearray()
        if len(buf) != n:
            raise self._bad(f"damaged ({name} ends early)")
        out = np.frombuffer(buf, dtype)
        return out.reshape(shape) if not shape else out.reshape((b - a, *shape[1:]))

    def whole(self, name: str) -> np.ndarray:
        shape = self.shape(name)
        return self.rows(name, 0, shape[0] if shape else 1)

    def close(self) -> None:
        self._fh.close()


def refuse_unknown_members(f: Path, data: dict, known: tuple[str, ...], fix: str) -> None:
    """A block's array no version of its format holds is refused, naming the nearest known one
    (as an unknown key of a JSON document is)."""
    for k in data:
        if k not in known:
            raise MapFormatError(f"{f}: unknown array {k!r} (did you mean "
                                 f"{sc.nearest(k, known)!r}?); {fix}")


def nonfinite_array(data: dict) -> str | None:
    """The first floating array of :data:`FEATURE_ARRAYS` in a block (checked in dtype and shape)
    holding a NaN or an infinity, with the row of the first; None when all are finite. A NaN
    landmark is no landmark: PnP takes it, and a map that holds some gives confident wrong
    fixes."""
    for name, (dtype, _) in FEATURE_ARRAYS.items():
        a = data[name]
        if np.dtype(dtype).kind == "f":
            bad = ~np.isfinite(a)
            if bad.any():
                row = int(np.flatnonzero(bad.reshape(len(a), -1).any(axis=1))[0])
                return f"{name} (row {row})"
    return None


def check_block_version(f: Path, data: dict, format_name: str, version: int, fix: str) -> None:
    """A block's scalar ``format`` and integer ``version`` (1 to ``version``; a newer one is
    refused as written by a newer vtr)."""
    if str(data["format"]) != format_name or data["version"].dtype.kind not in "iu" \
            or int(data["version"]) < 1:
        raise MapFormatError(f"{f}: not a {format_name} block; {fix}")
    if int(data["version"]) > version:
        raise MapFormatError(f"{f}: {format_name} version {int(data['version'])} is newer than "
                             f"this vtr reads (up to {version}): written by a newer vtr; "
                             "upgrade vtr")


class KeyframeWriter:
    """Writes keyframes into ``folder`` (inside a staged map) as they come: each block of
    ``BLOCK_SIZE`` vertices goes to its file when full, so teach holds at most one block in
    memory, not the route's."""

    def __init__(self, folder: Path, map_id: str):
        folder.mkdir()
        self.folder, self.map_id = folder, map_id
        self.count = 0
        self._pending: list[Keyframe] = []

    def append(self, kf: Keyframe) -> None:
        self._pending.append(kf)
        self.count += 1
        if len(self._pending) == BLOCK_SIZE:
            self._flush()

    def _flush(self) -> None:
        kfs, first = self._pending, self.count - len(self._pending)
        counts = np.array([len(k) for k in kfs], dtype=np.int64)
        arrays = {k: np.concatenate([getattr(kf, k) for kf in kfs]).astype(dtype)
                  for k, (dtype, _) in FEATURE_ARRAYS.items()}
        with open(self.folder / block_name(first // BLOCK_SIZE), "wb") as f:
            np.savez(
                f, format=np.array(KEYFRAMES_FORMAT), version=np.array(KEYFRAMES_VERSION),
                map_id=np.array(self.map_id), first_vertex=np.array(first),
                offsets=np.concatenate([[0], np.cumsum(counts)]), **arrays)
        self._pending = []

    def close(self) -> dict:
        """Write the last (partial) block; the ``map.json`` description of the store."""
        if self._pending:
            self._flush()
        return {"format": KEYFRAMES_FORMAT, "version": KEYFRAMES_VERSION,
                "block_size": BLOCK_SIZE, "detector": "ORB", "descriptor_bytes": 32,
                "frame": "vertex (base_link)", "count": self.count}


def check_description(map_json: Path, description: Any) -> None:
    """Check ``map.json``'s ``keyframes`` (at ``map_json``): format, a version this vtr reads
    (a newer one is refused as such first), the block size, then its keys and their types."""
    where = f"{map_json}: keyframes"
    if not isinstance(description, dict) or description.get("format") != KEYFRAMES_FORMAT:
        fmt = description.get("format") if isinstance(description, dict) else description
        raise MapFormatError(f"{where} are {fmt!r}, expected {KEYFRAMES_FORMAT!r}")
    version = description.get("version", 0)
    if type(version) is not int or version < 1:
        raise MapFormatError(f"{where}: version must be a positive integer, not "
                             f"{version!r}; teach the map again")
    if version > KEYFRAMES_VERSION:
        raise MapFormatError(f"{where}: format version {version} is newer than this vtr reads "
                             f"(up to {KEYFRAMES_VERSION}): written by a newer vtr; upgrade vtr")
    block_size = description.get("block_size", BLOCK_SIZE)
    if type(block_size) is not int or not 1 <= block_size <= MAX_BLOCK_SIZE:
        raise MapFormatError(f"{where}: block_size must be an integer 1-{MAX_BLOCK_SIZE}, "
                             f"not {block_size!r}; teach the map again")
    sc.check_document(description, {}, DESCRIPTION_FIELDS, where, MapFormatError,
                      "teach the map again", document=False)


def write_keyframes(folder: Path, keyframes: list[Keyframe], map_id: str) -> dict:
    """Write all keyframes as blocks into ``folder`` (inside a staged map); return the
    ``map.json`` description of the store."""
    writer = KeyframeWriter(folder, map_id)
    for kf in keyframes:
        writer.append(kf)
    return writer.close()


class KeyframeStore:
    """Loads a map's keyframes on demand, a few blocks at a time (least recently used out)."""

    def __init__(self, map_path: Path, description: dict, map_id: str, num_vertices: int,
                 depths: Callable[[np.ndarray], np.ndarray] | None = None):
        """``description``: map.json's ``keyframes``, as :func:`check_description` passed it;
        ``depths``: what moves a block's landmarks to the map's disparity offset when it is
        loaded (``MapInfo.keyframe_depths``; None: read as stored)."""
        self.depths = depths
        self.block_size = description.get("block_size", BLOCK_SIZE)
        self.folder = Path(map_path) / KEYFRAMES_DIR
        self.map_id = map_id
        self.num_vertices = num_vertices
        self._cache: OrderedDict[int, dict] = OrderedDict()

    def _block(self, b: int) -> dict:
        if b in self._cache:
            self._cache.move_to_end(b)
            return self._cache[b]
        f = check_regular(self.folder / block_name(b), "the map is incomplete (teach again)")
        n_kf = max(0, min(self.block_size, self.num_vertices - b * self.block_size))
        data = load_block(f, n_kf * (MAX_FEATURES * FEATURE_BYTES + 8) + 8,
                          len(_HEADER_MEMBERS) + len(FEATURE_ARRAYS),
                          f"larger than {n_kf} keyframes of at most {MAX_FEATURES} features "
                          "take; teach the map again", "the map is incomplete (teach again)",
                          "teach again")
        refuse_unknown_members(f, data, (*_HEADER_MEMBERS, *FEATURE_ARRAYS), "teach the map again")
        self._cache[b] = self._validate(f, b, data)
        if self.depths is not None:
            data["xyz"] = self.depths(data["xyz"])
        if len(self._cache) > CACHE_BLOCKS:
            self._cache.popitem(last=False)
        return data

    def _validate(self, f: Path, b: int, data: dict) -> dict:
        """The block's arrays checked against the format (a crafted block is an error naming
        the file, never a traceback or an index past the arrays); v1 blocks get the defaults
        of the fields they lack."""
        def bad(what: str) -> MapFormatError:
            return MapFormatError(f"{f}: {what}; teach the map again")

        for k in ("format", "version", "map_id", "first_vertex", "offsets", "uv", "desc", "xyz"):
            if k not in data:
                raise bad(f"no {k!r} array")
        scalars = {k: data[k] for k in ("format", "version", "map_id", "first_vertex")}
        if any(v.shape != () for v in scalars.values()):
            raise bad("format, version, map_id and first_vertex must be scalars")
        check_block_version(f, data, KEYFRAMES_FORMAT, KEYFRAMES_VERSION, "teach the map again")
        if str(data["map_id"]) != self.map_id:
            raise MapFormatError(f"{f}: belongs to another map (map_id differs)")
        first = int(data["first_vertex"]) if data["first_vertex"].dtype.kind in "iu" else -1
        if first != b * self.block_size:
            raise bad(f"first_vertex is {data['first_vertex']}, expected {b * self.block_size}")
        offsets = data["offsets"]
        k = min(self.block_size, self.num_vertices - first)
        if offsets.dtype.kind not in "iu" or offsets.shape != (k + 1,):
            raise bad(f"offsets must be {k + 1} integers (one more than the block's vertices)")
        n = int(offsets[-1])
        if int(offsets[0]) != 0 or np.any(np.diff(offsets) < 0):
            raise bad("offsets must start at 0 and never decrease")
        if np.any(np.diff(offsets) > MAX_FEATURES):
            raise bad(f"a keyframe of more than {MAX_FEATURES} features")
        n_lacking = 0
        for name, (dtype, width) in FEATURE_ARRAYS.items():
            if name not in data:  # version 1: no level, size or response
                n_lacking += 1
                data[name] = np.full(n, {"level": 0, "size": V1_SIZE_PX}.get(name, 0.0), dtype)
                continue
            shape = (n, width) if width else (n,)
            if data[name].dtype != dtype or data[name].shape != shape:
                raise bad(f"{name} must be {dtype_text(dtype)} of shape {shape}, not "
                          f"{dtype_text(data[name].dtype)} {data[name].shape}")
        if n_lacking and int(data["version"]) >= 2:
            raise bad("a version-2 block needs level, size and response")
        if (where := nonfinite_array(data)) is not None:
            raise bad(f"{where} is not finite (NaN or infinite)")
        return data

    def __getitem__(self, vertex: int) -> Keyframe:
        if not 0 <= vertex < self.num_vertices:
            raise IndexError(vertex)
        data = self._block(vertex // self.block_size)
        i = vertex - int(data["first_vertex"])
        a, b = int(data["offsets"][i]), int(data["offsets"][i + 1])
        return Keyframe(*(data[k][a:b] for k in FEATURE_ARRAYS))

    @property
    def cached_blocks(self) -> int:
        return len(self._cache)
