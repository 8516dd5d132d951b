"""Keyframes of a map: per vertex, feature positions, ORB descriptors and 3D landmarks.

Stored in blocks of ``BLOCK_SIZE`` consecutive vertices (``keyframes/block_NNNNNN.npz``) so that
repeat loads only the blocks near the robot: the memory a map needs does not grow with its
length. Landmarks are in the vertex frame (base_link at the vertex, REP 103).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vtr_cli.errors import MapFormatError

KEYFRAMES_FORMAT = "vtr-keyframes"
KEYFRAMES_VERSION = 1
KEYFRAMES_DIR = "keyframes"
BLOCK_SIZE = 64
CACHE_BLOCKS = 8


@dataclass(frozen=True)
class Keyframe:
    """One vertex's features: pixel positions in the left image (px), descriptors, landmarks (m)."""

    uv: np.ndarray  # N x 2 float32
    desc: np.ndarray  # N x 32 uint8
    xyz: np.ndarray  # N x 3 float32, in the vertex (base_link) frame

    def __len__(self) -> int:
        return int(self.uv.shape[0])

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, Keyframe) and np.array_equal(self.uv, other.uv)
                and np.array_equal(self.desc, other.desc) and np.array_equal(self.xyz, other.xyz))

    __hash__ = None  # type: ignore[assignment]


def block_name(block: int) -> str:
    return f"block_{block:06d}.npz"


def write_keyframes(folder: Path, keyframes: list[Keyframe], map_id: str) -> dict:
    """Write all keyframes as blocks into ``folder`` (inside a staged map); return the
    ``map.json`` description of the store."""
    folder.mkdir()
    for b in range(0, len(keyframes), BLOCK_SIZE):
        kfs = keyframes[b:b + BLOCK_SIZE]
        counts = np.array([len(k) for k in kfs], dtype=np.int64)
        with open(folder / block_name(b // BLOCK_SIZE), "wb") as f:
            np.savez(
                f, format=np.array(KEYFRAMES_FORMAT), version=np.array(KEYFRAMES_VERSION),
                map_id=np.array(map_id), first_vertex=np.array(b),
                offsets=np.concatenate([[0], np.cumsum(counts)]),
                uv=np.concatenate([k.uv for k in kfs]).astype(np.float32),
                desc=np.concatenate([k.desc for k in kfs]).astype(np.uint8),
                xyz=np.concatenate([k.xyz for k in kfs]).astype(np.float32))
    return {"format": KEYFRAMES_FORMAT, "version": KEYFRAMES_VERSION, "block_size": BLOCK_SIZE,
            "detector": "ORB", "descriptor_bytes": 32, "frame": "vertex (base_link)",
            "count": len(keyframes)}


class KeyframeStore:
    """Loads a map's keyframes on demand, a few blocks at a time (least recently used out)."""

    def __init__(self, map_path: Path, description: dict, map_id: str, num_vertices: int):
        if description.get("format") != KEYFRAMES_FORMAT:
            raise MapFormatError(f"{map_path}: keyframes are {description.get('format')!r}, "
                                 f"expected {KEYFRAMES_FORMAT!r}")
        if int(description.get("version", 0)) > KEYFRAMES_VERSION:
            raise MapFormatError(f"{map_path}: keyframe format version "
                                 f"{description.get('version')} is newer than this vtr reads; "
                                 "upgrade vtr")
        self.folder = Path(map_path) / KEYFRAMES_DIR
        self.block_size = int(description.get("block_size", BLOCK_SIZE))
        self.map_id = map_id
        self.num_vertices = num_vertices
        self._cache: OrderedDict[int, dict] = OrderedDict()

    def _block(self, b: int) -> dict:
        if b in self._cache:
            self._cache.move_to_end(b)
            return self._cache[b]
        f = self.folder / block_name(b)
        try:
            with np.load(f, allow_pickle=False) as z:
                data = {k: z[k] for k in ("format", "version", "map_id", "first_vertex",
                                          "offsets", "uv", "desc", "xyz")}
        except FileNotFoundError:
            raise MapFormatError(f"{f}: missing; the map is incomplete (teach again)") from None
        except Exception as exc:  # noqa: BLE001 - a damaged zip raises many kinds of error
            raise MapFormatError(f"{f}: damaged ({exc.__class__.__name__}); teach again") from None
        if str(data["format"]) != KEYFRAMES_FORMAT or int(data["version"]) > KEYFRAMES_VERSION:
            raise MapFormatError(f"{f}: not a {KEYFRAMES_FORMAT} v{KEYFRAMES_VERSION} block")
        if str(data["map_id"]) != self.map_id:
            raise MapFormatError(f"{f}: belongs to another map (map_id differs)")
        self._cache[b] = data
        if len(self._cache) > CACHE_BLOCKS:
            self._cache.popitem(last=False)
        return data

    def __getitem__(self, vertex: int) -> Keyframe:
        if not 0 <= vertex < self.num_vertices:
            raise IndexError(vertex)
        data = self._block(vertex // self.block_size)
        i = vertex - int(data["first_vertex"])
        a, b = int(data["offsets"][i]), int(data["offsets"][i + 1])
        return Keyframe(data["uv"][a:b], data["desc"][a:b], data["xyz"][a:b])

    @property
    def cached_blocks(self) -> int:
        return len(self._cache)
