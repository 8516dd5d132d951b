"""Experiences of a map: what repeats saw of its vertices (multi-experience localization, as in
VT&R3 after Paton et al., "Bridging the appearance gap", IROS 2016, and MacTavish et al.,
"Selective memory", 2017).

An experience is a keyframe a repeat took near a vertex where it localized, its landmarks
already chained into that taught vertex's frame (through the frame's estimated pose), so that
relocalizing against it gives the pose to the taught route as the teach keyframe does. Stored in
``experiences/`` of a map of version 2 (docs/FORMAT.md):

- ``index.json`` (``vtr-experiences``): every experience's id, vertex, the trial that added it,
  its feature count, and how often and when it last localized a frame (what ranks and drops);
- ``block_NNNNNN.npz``: the experiences of vertices ``[N * block_size, (N + 1) * block_size)``,
  as keyframe blocks plus ids, vertices and ``T_vertex_keyframe`` (the frame's base_link pose in
  the vertex frame), so that repeat loads only the blocks near the robot.

The folder is replaced as a whole (staged, then swapped in, under the map's lock) after the
folder of the trial that added them: a crash before the trial is written leaves the map's
experiences as they were, one after it leaves a staged set the next repeat puts in place.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import uuid
import zipfile
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from vtr_cli import validation as sc
from vtr_cli.errors import MapFormatError, VtrError
from vtr_cli.model.keyframe import FEATURE_ARRAYS, Keyframe
from vtr_cli.store.atomic import (
    atomic_write_text,
    dead_staged_dirs,
    fsync_tree,
    remove_dead_temps,
    staged_dir,
    swap_in,
)
from vtr_cli.store.keyframes import (
    BLOCK_SIZE,
    CACHE_BLOCKS,
    FEATURE_BYTES,
    MAX_FEATURES,
    StoredArrays,
    block_name,
    check_block_version,
    check_regular,
    dtype_text,
    nonfinite_array,
)
from vtr_cli.store.table import dump_json, read_json

EXPERIENCES_FORMAT = "vtr-experiences"
EXPERIENCES_VERSION = 1
EXPERIENCES_DIR = "experiences"
INDEX_FILE = "index.json"
TRIAL_FILE = "trial.json"  # the trial that wrote the set, and the set's id (its summary's too)
TRIAL_FORMAT = "vtr-experiences-trial"
MAX_TRIAL_FILE_BYTES = 4096  # what vtr writes there takes about 250 B
TEACH = -1  # the experience id of a vertex's teach keyframe (the step table's experience_id)
NOT_RELOCALIZED = -2  # a step no keyframe localized (dead-reckoned, lost, or truth)
# a vertex keeps at most this many (besides its teach keyframe) unless --experiences says
# otherwise: relocalization tries two keyframes a vertex a frame (the best-ranked and the teach
# one, or the next), so more than a few stay untried; four cover a day's broad changes of light
# (morning, noon, afternoon, dusk) with the one added last always among them
DEFAULT_PER_VERTEX = 4
MAX_PER_VERTEX = 64  # --experiences above this is refused: the map would grow with the trials
POSE_BYTES = 16 * 8  # T_vertex_keyframe, float64
MAX_INDEX_BYTES = 64 << 20
MAX_NEXT_ID = 2**62  # ids are int64 in the blocks: room left for every id a repeat adds
# an entry's numbers: counts within the room ids have (int64, MAX_NEXT_ID), as every trial
# number and frame count a map reaches is
_ENTRY_COUNT = sc.satisfying(sc.count, "an integer from 0 to 2**62", lambda v: v <= MAX_NEXT_ID)
_ENTRY_FIELDS = {"id": _ENTRY_COUNT, "vertex": _ENTRY_COUNT, "trial": _ENTRY_COUNT,
                 "features": _ENTRY_COUNT, "matched_frames": _ENTRY_COUNT,
                 "last_matched_trial": _ENTRY_COUNT}
_FIX = "delete the map's experiences/ folder (the teach keyframes are untouched)"
_TRIAL_FIELDS = {"trial": sc.count, "set_id": sc.text}  # trial.json besides format and version
# what one entry of index.json may take: twice what vtr writes for one whose every field is
# MAX_NEXT_ID (a JSON index is parsed whole: 20 MB of "{}," would be 7 million dicts, 1.5 GB)
ENTRY_BYTES = 2 * len(json.dumps(dict.fromkeys(_ENTRY_FIELDS, MAX_NEXT_ID), indent=4))


@dataclass(frozen=True)
class Experience:
    """One experience of ``vertex``: added by ``trial``; ``matched_frames`` frames of later
    repeats localized against it, the last in ``last_matched_trial`` (``trial`` until then)."""

    id: int
    vertex: int
    trial: int
    features: int
    matched_frames: int = 0
    last_matched_trial: int = 0

    @property
    def bytes(self) -> int:
        """What its arrays take in the block (B)."""
        return self.features * FEATURE_BYTES + POSE_BYTES

    def usefulness(self) -> tuple[int, int, int]:
        """Sort key, larger is kept longer: the more recently, then the more often it matched,
        then the newer (MacTavish et al.: recent use predicts future use)."""
        return self.last_matched_trial, self.matched_frames, self.id


@dataclass(frozen=True)
class NewExperience:
    """A keyframe a repeat offers as an experience of ``vertex`` (landmarks in its frame)."""

    vertex: int
    keyframe: Keyframe
    T_vertex_keyframe: np.ndarray  # 4x4, the frame's base_link in the vertex frame


@dataclass(frozen=True)
class ExperienceUpdate:
    """What one repeat changed: experiences added and dropped, then all there are and bytes."""

    added: int
    dropped: int
    total: int
    bytes: int
    set_id: str | None = None  # the staged set's id (trial.json), None when nothing changed


class ExperienceStore:
    """A map's experiences: the index at once, the blocks on demand (least recently used out).

    A folder that is not there is a map without experiences; so is a version-1 map (``read``
    False), whatever its folder holds."""

    def __init__(self, map_path: Path, map_id: str, num_vertices: int, read: bool = True):
        self.folder = Path(map_path) / EXPERIENCES_DIR
        self.map_id = map_id
        self.num_vertices = num_vertices
        self.block_size = BLOCK_SIZE
        self.next_id = 0
        self.entries: dict[int, Experience] = {}
        self._cache: OrderedDict[int, dict] = OrderedDict()
        if read and (self.folder.exists() or self.folder.is_symlink()):
            self._read_index()
        self.on_disk = dict(self.entries)  # the index as read: what the blocks hold
        self._index_vertices()

    def _index_vertices(self) -> None:
        self.by_vertex: dict[int, list[Experience]] = {}
        for e in self.entries.values():
            self.by_vertex.setdefault(e.vertex, []).append(e)

    def forget_trials_from(self, trial: int) -> int:
        """Leave out the experiences trials ``trial`` and later added (``repeat --force``
        discards those trials): from here on they are neither tried nor kept, and the next
        :func:`staged_experiences` writes the set without them. Returns how many."""
        gone = [i for i, e in self.entries.items() if e.trial >= trial]
        for i in gone:
            del self.entries[i]
        self._index_vertices()
        return len(gone)

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def bytes(self) -> int:
        return sum(e.bytes for e in self.entries.values())

    def at(self, vertex: int) -> list[Experience]:
        """The experiences of ``vertex`` (oldest first)."""
        return self.by_vertex.get(vertex, [])

    def _read_index(self) -> None:
        f = self.folder / INDEX_FILE
        if f.is_symlink() or (f.exists() and not f.is_file()):
            raise MapFormatError(f"{f}: not a regular file; {_FIX}")
        limit = min(MAX_INDEX_BYTES, 4096 + self.num_vertices * MAX_PER_VERTEX * ENTRY_BYTES)
        if f.exists() and f.stat().st_size > limit:
            raise MapFormatError(f"{f}: larger than {MAX_PER_VERTEX} experiences a vertex of "
                                 f"this map take ({limit} B); {_FIX}")
        doc = read_json(f, EXPERIENCES_FORMAT, EXPERIENCES_VERSION, MapFormatError, _FIX, limit)
        sc.check_document(doc, {"map_id": sc.text, "block_size": sc.count, "next_id": sc.count,
                                "experiences": sc.array}, {}, str(f),
                          MapFormatError, _FIX)
        if doc["map_id"] != self.map_id:
            raise MapFormatError(f"{f}: belongs to another map (map_id differs); {_FIX}")
        if doc["block_size"] != BLOCK_SIZE:
            raise MapFormatError(f"{f}: block_size {doc['block_size']!r:.40}, this vtr writes "
                                 f"and reads {BLOCK_SIZE}; {_FIX}")
        if len(doc["experiences"]) > self.num_vertices * MAX_PER_VERTEX:
            raise MapFormatError(f"{f}: more than {MAX_PER_VERTEX} experiences a vertex; {_FIX}")
        if doc["next_id"] > MAX_NEXT_ID:
            raise MapFormatError(f"{f}: next_id {doc['next_id']} beyond {MAX_NEXT_ID}; {_FIX}")
        self.next_id = doc["next_id"]
        for i, e in enumerate(doc["experiences"]):
            where = f"{f}: experiences[{i}]"
            if not isinstance(e, dict):
                raise MapFormatError(f"{where}: not an object; {_FIX}")
            sc.check_document(e, _ENTRY_FIELDS, {}, where, MapFormatError, _FIX, document=False)
            exp = Experience(**{k: e[k] for k in _ENTRY_FIELDS})
            if exp.vertex >= self.num_vertices or exp.features > MAX_FEATURES \
                    or exp.id >= self.next_id or exp.id in self.entries:
                raise MapFormatError(f"{where}: vertex, features or id out of range (or an id "
                                     f"twice); {_FIX}")
            self.entries[exp.id] = exp

    def _block(self, b: int) -> dict:
        """Block ``b``'s small arrays (ids, vertices, offsets, poses), checked against the
        index, and its keyframe arrays opened to be read an experience at a time
        (:class:`~vtr_cli.store.keyframes.StoredArrays`): what a block holds within every
        bound (64 experiences of 4,000 features at each of 64 vertices, 1 GB) is never in
        memory at once, only the experiences asked for."""
        if b in self._cache:
            self._cache.move_to_end(b)
            return self._cache[b]
        f = self.regular_block(b)
        ids = sorted(e.id for e in self.on_disk.values() if e.vertex // self.block_size == b)
        k, n = len(ids), sum(self.on_disk[i].features for i in ids)
        # each member bounded before reading by what the index's experiences take
        limits = {"format": 1024, "version": 64, "map_id": 1024, "ids": 8 * k, "vertex": 8 * k,
                  "offsets": 8 * (k + 1), "T_vertex_keyframe": POSE_BYTES * k,
                  **{name: n * np.dtype(dtype).itemsize * max(width, 1)
                     for name, (dtype, width) in FEATURE_ARRAYS.items()}}
        arrays = StoredArrays(f, limits, _FIX, f"larger than its experiences in {INDEX_FILE} "
                                              f"take; {_FIX}")
        try:
            data = self._validate(f, arrays, ids)
        except BaseException:
            arrays.close()
            raise
        self._cache[b] = data
        if len(self._cache) > CACHE_BLOCKS:
            self._cache.popitem(last=False)[1]["arrays"].close()
        return data

    def regular_block(self, b: int) -> Path:
        """The file of block ``b``, refused unless it is a regular file (a link leads out of
        the map, a FIFO would block the reader forever)."""
        return check_regular(self.folder / block_name(b), _FIX)

    def _validate(self, f: Path, arrays: StoredArrays, ids: list[int]) -> dict:
        """The block checked against the format and the index (a crafted block is an error
        naming the file, never a traceback or an index past the arrays): its small arrays
        read, its keyframe arrays' dtypes and shapes from their headers."""
        def bad(what: str) -> MapFormatError:
            return MapFormatError(f"{f}: {what}; {_FIX}")

        need = ("format", "version", "map_id", "ids", "vertex", "offsets", "T_vertex_keyframe",
                *FEATURE_ARRAYS)
        for k in need:
            if k not in arrays:
                raise bad(f"no {k!r} array")
        if any(arrays.shape(k) != () for k in ("format", "version", "map_id")):
            raise bad("format, version and map_id must be scalars")
        data = {k: arrays.whole(k) for k in ("format", "version", "map_id")}
        check_block_version(f, data, EXPERIENCES_FORMAT, EXPERIENCES_VERSION, _FIX)
        if str(data["map_id"]) != self.map_id:
            raise MapFormatError(f"{f}: belongs to another map (map_id differs)")
        k = len(ids)
        for name, shape in (("ids", (k,)), ("vertex", (k,)), ("offsets", (k + 1,))):
            if arrays.dtype(name).kind not in "iu" or arrays.shape(name) != shape:
                raise bad(f"{name} must be {shape[0]} integers")
            data[name] = arrays.whole(name)
        if not np.array_equal(data["ids"], ids):
            raise bad(f"its experiences are not the ones {INDEX_FILE} lists")
        if not np.array_equal(data["vertex"], [self.on_disk[i].vertex for i in ids]):
            raise bad(f"vertices differ from {INDEX_FILE}")
        if arrays.dtype("T_vertex_keyframe") != np.float64 or \
                arrays.shape("T_vertex_keyframe") != (k, 4, 4):
            raise bad("T_vertex_keyframe must be finite float64 of shape (n, 4, 4)")
        T = data["T_vertex_keyframe"] = arrays.whole("T_vertex_keyframe")
        if not np.all(np.isfinite(T)):
            raise bad("T_vertex_keyframe must be finite float64 of shape (n, 4, 4)")
        offsets = data["offsets"]
        if int(offsets[0]) != 0 or not np.array_equal(np.diff(offsets),
                                                      [self.on_disk[i].features for i in ids]):
            raise bad(f"offsets disagree with the feature counts in {INDEX_FILE}")
        n = int(offsets[-1])
        for name, (dtype, width) in FEATURE_ARRAYS.items():
            shape = (n, width) if width else (n,)
            if arrays.dtype(name) != dtype or arrays.shape(name) != shape:
                raise bad(f"{name} must be {dtype_text(dtype)} of shape {shape}, not "
                          f"{dtype_text(arrays.dtype(name))} {arrays.shape(name)}")
        data["arrays"] = arrays
        data["row"] = {int(i): j for j, i in enumerate(ids)}
        return data

    def _rows(self, exp_id: int) -> tuple[dict, int, int]:
        data = self._block(self.on_disk[exp_id].vertex // self.block_size)
        j = data["row"][exp_id]
        return data, int(data["offsets"][j]), int(data["offsets"][j + 1])

    def rows(self, exp_id: int, name: str) -> np.ndarray:
        """Array ``name`` (of the keyframe arrays) of experience ``exp_id``, as stored."""
        data, a, b = self._rows(exp_id)
        return data["arrays"].rows(name, a, b)

    def keyframe(self, exp_id: int) -> Keyframe:
        """The keyframe of experience ``exp_id`` (landmarks in its vertex's frame), read from
        its block now; refused when a value is not finite (a NaN landmark would give
        confident wrong fixes)."""
        data, a, b = self._rows(exp_id)
        kf = {k: data["arrays"].rows(k, a, b) for k in FEATURE_ARRAYS}
        if (where := nonfinite_array(kf)) is not None:
            name, row = where[:-1].split(" (row ")
            raise MapFormatError(f"{data['arrays'].path}: {name} (row {a + int(row)}) is not "
                                 f"finite (NaN or infinite); {_FIX}")
        return Keyframe(*(kf[k] for k in FEATURE_ARRAYS))

    def pose(self, exp_id: int) -> np.ndarray:
        """``T_vertex_keyframe`` of experience ``exp_id``."""
        data = self._block(self.on_disk[exp_id].vertex // self.block_size)
        return data["T_vertex_keyframe"][data["row"][exp_id]].copy()


def views_wanted(new: list[NewExperience], fixed_at: set[int],
                 held: Callable[[int], bool]) -> list[NewExperience]:
    """Of the views a repeat offers, the ones a map lacks: all but those of vertices that already
    hold an experience (``held(vertex)``) and where a frame of the repeat nearest the vertex
    (the frames its view is chosen from) was matched by a stored view, giving a fix taken at
    once (``fixed_at``). There another view would be tried only after the one that matched, so
    it (the same log repeated gives the same frames) would never be matched; a vertex the map
    holds only by its teach keyframe keeps its poorly matched view, which a later trial in other
    light needs."""
    return [x for x in new if not (x.vertex in fixed_at and held(x.vertex))]


def update_experiences(store: ExperienceStore, trial: int, new: list[NewExperience],
                       matched: dict[int, int], max_per_vertex: int) -> ExperienceUpdate:
    """Store what repeat trial ``trial`` saw at once (:func:`staged_experiences` with
    nothing to write between staging and the swap)."""
    with staged_experiences(store, trial, new, matched, max_per_vertex) as up:
        return up


@contextlib.contextmanager
def staged_experiences(store: ExperienceStore, trial: int, new: list[NewExperience],
                       matched: dict[int, int], max_per_vertex: int
                       ) -> Iterator[ExperienceUpdate]:
    """Stage what repeat trial ``trial`` saw (the caller holds the map's lock); the ``with``
    body writes the trial (its summary carrying ``set_id``), and leaving it swaps the staged
    folder in: the experiences of a trial go in with it, one swap after its folder.

    ``matched`` counts the frames each experience localized; ``new`` are added (each kept: the
    newest view of its vertex), and a vertex with more than ``max_per_vertex`` drops the least
    useful (:meth:`Experience.usefulness`). Blocks whose vertices changed are written anew, the
    others hard-linked (copied where the file system cannot link) into the staged folder, whose
    ``trial.json``, written last, names the trial and ``set_id``. A run killed in the body
    leaves that folder beside ``experiences/``: :func:`recover_experiences` swaps it in if
    its trial is there with that ``set_id``, else deletes it. Nothing changed: nothing staged
    (``set_id`` None).
    """
    if max_per_vertex < 1:
        raise ValueError("max_per_vertex must be >= 1 (0: the caller stores nothing)")
    entries = dict(store.entries)
    for i, n in matched.items():
        if i in entries and n > 0:
            e = entries[i]
            entries[i] = replace(e, matched_frames=e.matched_frames + n, last_matched_trial=trial)
    next_id = store.next_id
    fresh: dict[int, NewExperience] = {}
    for x in new:
        entries[next_id] = Experience(next_id, x.vertex, trial, len(x.keyframe), 0, trial)
        fresh[next_id] = x
        next_id += 1
    per_vertex: dict[int, list[Experience]] = {}
    for e in entries.values():
        per_vertex.setdefault(e.vertex, []).append(e)
    dropped = set(store.on_disk) - set(store.entries)  # forgotten (forget_trials_from)
    for es in per_vertex.values():
        old = sorted((e for e in es if e.id not in fresh), key=Experience.usefulness,
                     reverse=True)
        room = max(max_per_vertex - sum(e.id in fresh for e in es), 0)
        dropped.update(e.id for e in old[room:])
    for i in dropped:
        entries.pop(i, None)
    touched = {entries[i].vertex // store.block_size for i in fresh} | \
        {store.on_disk[i].vertex // store.block_size for i in dropped}
    up = ExperienceUpdate(len(fresh), len(dropped), len(entries),
                          sum(e.bytes for e in entries.values()))
    if not touched and entries == store.on_disk:
        yield up
        return
    doc = {"format": EXPERIENCES_FORMAT, "version": EXPERIENCES_VERSION,
           "map_id": store.map_id, "block_size": store.block_size, "next_id": next_id,
           "experiences": [asdict(entries[i]) for i in sorted(entries)]}
    up = replace(up, set_id=uuid.uuid4().hex)
    with staged_dir(store.folder) as tmp:
        for b in sorted({e.vertex // store.block_size for e in entries.values()}):
            if b not in touched:  # blocks are never written in place: a link is a copy
                _keep(store.regular_block(b), tmp / block_name(b))
                continue
            ids = sorted(i for i, e in entries.items() if e.vertex // store.block_size == b)
            poses = [fresh[i].T_vertex_keyframe if i in fresh else store.pose(i) for i in ids]

            def rows(i: int, name: str) -> np.ndarray:
                return getattr(fresh[i].keyframe, name) if i in fresh else store.rows(i, name)
            _write_block(tmp / block_name(b), store.map_id, ids,
                         [entries[i].vertex for i in ids], [entries[i].features for i in ids],
                         rows, poses)
        atomic_write_text(tmp / INDEX_FILE, dump_json(doc))
        atomic_write_text(tmp / TRIAL_FILE, dump_json(
            {"format": TRIAL_FORMAT, "version": 1, "trial": trial, "set_id": up.set_id}))
        fsync_tree(tmp)  # complete on disk before the trial that names it is written
        yield up


def _keep(src: Path, dst: Path) -> None:
    """An unchanged block into a staged folder: a hard link, or a copy where none can be."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


def recover_experiences(map_path: Path,
                        newest: Callable[[], tuple[int | None, str | None]]) -> list[str]:
    """Finish what a run killed between its trial's write and its experiences' swap left
    (call under the map's lock, after the trials are recovered and before experiences are
    staged): a dead process's staged folder whose ``trial.json`` names the newest trial and
    that trial's set id (``newest()``: from its summary, asked only when such a folder is
    there) is swapped in; the others are deleted (their trial was never written, or they are
    the old set a swap had put aside). Returns what was done, one sentence each."""
    done = []
    final = Path(map_path) / EXPERIENCES_DIR
    staged = dead_staged_dirs(final.parent, final.name)
    last_trial, set_id = newest() if staged else (None, None)
    for p in staged:
        doc = None
        with contextlib.suppress(VtrError, OSError):  # a link, FIFO or bulk: not a set of ours
            f = check_regular(p / TRIAL_FILE, _FIX)
            if f.stat().st_size <= MAX_TRIAL_FILE_BYTES:
                doc = read_json(f, TRIAL_FORMAT, 1, MapFormatError, _FIX)
        if isinstance(doc, dict):  # a set of ours: an unknown key is refused, not ignored
            sc.check_document(doc, {}, _TRIAL_FIELDS, str(p / TRIAL_FILE), MapFormatError,
                              f"delete {p}")
        if (set_id is not None and isinstance(doc, dict) and doc.get("trial") == last_trial
                and doc.get("set_id") == set_id):
            swap_in(p, final)
            done.append(f"put in place the experiences of trial {last_trial}, which an "
                        "interrupted repeat had written the trial of but not swapped in")
    remove_dead_temps(final.parent, final.name)
    return done


def _write_block(path: Path, map_id: str, ids: list[int], vertices: list[int],
                 counts: list[int], rows: Callable[[int, str], np.ndarray],
                 poses: list[np.ndarray]) -> None:
    """Write an experience block as ``np.savez`` does (uncompressed ``.npy`` members), each
    keyframe array streamed an experience at a time (``rows(id, name)``: its ``counts`` rows),
    so that rewriting a block holds one experience in memory, not the block."""
    n = int(sum(counts))
    small = {"format": np.array(EXPERIENCES_FORMAT), "version": np.array(EXPERIENCES_VERSION),
             "map_id": np.array(map_id), "ids": np.array(ids, dtype=np.int64),
             "vertex": np.array(vertices, dtype=np.int64),
             "offsets": np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
             "T_vertex_keyframe": np.array(poses, dtype=np.float64).reshape(-1, 4, 4)}
    with open(path, "wb") as f, zipfile.ZipFile(f, "w", zipfile.ZIP_STORED,
                                                allowZip64=True) as z:
        for name, arr in small.items():
            with z.open(f"{name}.npy", "w", force_zip64=True) as m:
                np.lib.format.write_array(m, arr, allow_pickle=False)
        for name, (dtype, width) in FEATURE_ARRAYS.items():
            shape = (n, width) if width else (n,)
            with z.open(f"{name}.npy", "w", force_zip64=True) as m:
                np.lib.format.write_array_header_1_0(m, {
                    "descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                    "fortran_order": False, "shape": shape})
                for i, c in zip(ids, counts, strict=True):
                    part = np.ascontiguousarray(rows(i, name), dtype=dtype)
                    if part.shape != ((c, width) if width else (c,)):
                        raise ValueError(f"experience {i}: {name} of shape {part.shape}, "
                                         f"{c} rows expected")
                    m.write(part.tobytes())
