"""The map folder: ``map.json`` (identity and provenance) and ``vertices.csv`` (the taught path).

See docs/FORMAT.md. A map is written once, by teach, into a staged folder that is renamed into
place; trials are added later under ``trials/`` (``vtr_cli.store.trials``), and from map version
2 on the experiences repeats saw under ``experiences/`` (``vtr_cli.store.experiences``; a
version-1 map reads as one without experiences, and becomes version 2 when a repeat adds some).
"""

from __future__ import annotations

import contextlib
import errno
import functools
import math
import os
import uuid
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from vtr_cli import validation as sc
from vtr_cli.errors import MapFormatError, OutputExistsError, VtrError
from vtr_cli.model.camera import MAX_IMAGE_SIDE, at_disparity_offset
from vtr_cli.model.keyframe import Keyframe
from vtr_cli.model.vertices import MAX_FRAME_TRAVEL_M, VERTEX_COLUMNS, Vertices
from vtr_cli.store.atomic import TMP_PREFIX, atomic_write_text, staged_dir
from vtr_cli.store.experiences import ExperienceStore
from vtr_cli.store.keyframes import (
    DISPARITY_OFFSET,
    KEYFRAMES_DIR,
    KeyframeStore,
    check_description,
    write_keyframes,
)
from vtr_cli.store.lock import map_lock
from vtr_cli.store.regular import read_regular
from vtr_cli.store.table import (
    MAX_DOCUMENT_BYTES,
    dump_json,
    read_json,
    read_table,
    write_table,
)

MAP_FORMAT = "vtr-map"
MAP_VERSION = 3  # 2: experiences/ (version-1 maps still read, without experiences);
# 3: source.log_identity (the teach log's, checked before true errors are taken from it)
VERTICES_FORMAT = "vtr-vertices"
VERTICES_VERSION = 1
MAP_FILE = "map.json"
VERTICES_FILE = "vertices.csv"
TRIALS_DIR = "trials"
VERTEX_OPTIONAL = ("tracked",)  # teach from a log
VERTEX_META = {"map_id": sc.text, "rows": sc.count}


@dataclass(frozen=True)
class MapInfo:
    """Contents of ``map.json``."""

    map_id: str
    created_utc: str
    source: dict[str, Any]
    vertex_spacing_m: float
    vertex_rotation_deg: float
    num_vertices: int
    length_m: float
    keyframes: dict[str, Any] | None = None
    camera: dict[str, Any] | None = None  # teach from a log: calibration and T_base_camera

    @property
    def disparity_offset_px(self) -> float:
        """The map's stereo disparity offset (px, ``camera``'s): what its keyframes' depths are
        read at and repeat brings live points to (0 in a map taught before vtr estimated it,
        or without a camera)."""
        return float((self.camera or {}).get("disparity_offset_px", 0.0))

    def keyframe_depths(self) -> Callable[[np.ndarray], np.ndarray] | None:
        """The function that brings a keyframe block's landmarks (N x 3 float32, vertex frame)
        from the offset they were stored at (``keyframes.disparity_offset_px``: teach stores
        the raw triangulated depths, 0 px) to the map's, along their rays in the left camera
        (``model.camera.at_disparity_offset``); None when there is nothing to move: maps whose
        ``keyframes`` lack the key (taught before it, each keyframe at the teach VO's running
        estimate then) read as stored."""
        stored = (self.keyframes or {}).get("disparity_offset_px")
        if stored is None or self.camera is None or self.disparity_offset_px == stored:
            return None
        c = self.camera["calibration"]
        fb, delta = c["fx_px"] * c["baseline_m"], self.disparity_offset_px - stored
        T_base_cam = np.asarray(self.camera["T_base_camera"], dtype=float).reshape(4, 4)
        R, t = T_base_cam[:3, :3], T_base_cam[:3, 3]

        def move(xyz: np.ndarray) -> np.ndarray:
            cam = (xyz.astype(np.float64) - t) @ R  # R^T (x - t): the left camera's frame
            return (at_disparity_offset(cam, fb, delta) @ R.T + t).astype(xyz.dtype)

        return move


# every key a vtr ever wrote in map.json (docs/FORMAT.md; git history of teach and of these
# readers: none has been dropped, so there are no legacy ones): any other is refused
GRAVITY_FIELDS = {"aligned": sc.flag, "imu_topic": sc.optional(sc.text), "samples": sc.count,
                  "tilt_deg": sc.number_or_null, "note": sc.text}
# the teach log's vtr_sim metadata record (record.sim_metadata), which teach copies: every key
# `vtr sim record` ever wrote there (pass, scenario, scenario_sha256, stamp_origin_ns, trial
# since the record exists, robot and time_of_day_h since the plant and the light), each value
# a string as MCAP metadata holds it
RECORDED_BY_FIELDS = {"pass": sc.one_of("teach", "repeat"), "scenario": sc.text,
                      "scenario_sha256": sc.hex_digest(64), "stamp_origin_ns": sc.integer_text,
                      "trial": sc.integer_text, "time_of_day_h": sc.number_text,
                      "robot": sc.json_object_text}
# the teach log's identity (map.json version 3): its size, the stamps of its first and last
# stereo frames taught, and a digest of its ground truth (None: it has none)
LOG_IDENTITY_FIELDS = {"size_bytes": sc.count, "first_stamp_ns": sc.integer,
                       "last_stamp_ns": sc.integer, "truth_poses": sc.count,
                       "truth_sha256": sc.optional(sc.hex_digest(64))}
SOURCE_FIELDS = {"kind": sc.text, "scenario": sc.text, "scenario_file": sc.text,
                 "scenario_sha256": sc.text, "teach_speed_mps": sc.number, "log": sc.text,
                 "odometry": sc.text, "gravity": sc.record(GRAVITY_FIELDS),
                 "recorded_by": sc.record(RECORDED_BY_FIELDS),
                 "log_identity": sc.record(LOG_IDENTITY_FIELDS)}
MAP_FIELDS = {
    "map_id": sc.text, "created_utc": sc.text, "source": sc.record(SOURCE_FIELDS),
    "vertex_spacing_m": sc.positive, "vertex_rotation_deg": sc.number,
    "num_vertices": sc.count, "length_m": sc.number,
}
MAP_OPTIONAL = {"keyframes": sc.optional(sc.mapping), "camera": sc.optional(sc.mapping)}


CAMERA_FIELDS = {"calibration": sc.mapping, "T_base_camera": sc.numbers(16)}
# disparity_offset_px: the teach VO's final estimate (StereoVO.disparity_offset_px), the one
# offset of the map's depths: keyframes are read at it (``keyframes.disparity_offset_px``, see
# VtrMap.keyframes) and repeat brings live points to it; absent in maps taught before it was
# written: 0 px
CAMERA_OPTIONAL = {"extrinsic_source": sc.text, "left": sc.text, "right": sc.text,
                   "disparity_offset_px": DISPARITY_OFFSET}
# a side of the images: at most what a log's image may have (the map's images came from one)
_SIDE = sc.satisfying(sc.positive_count, f"a positive integer <= {MAX_IMAGE_SIDE}",
                      lambda v: v <= MAX_IMAGE_SIDE)
CALIBRATION_FIELDS = {"width": _SIDE, "height": _SIDE,
                      "fx_px": sc.positive,
                      "fy_px": sc.positive, "cx_px": sc.number, "cy_px": sc.number,
                      "baseline_m": sc.positive}
CALIBRATION_OPTIONAL = {"source": sc.text, "rectify": sc.flag, "distortion_model": sc.text,
                        "rectified_fov_deg": sc.number_or_null, "cx_right_px": sc.number}


@dataclass(frozen=True, eq=False)
class VtrMap:
    """A loaded map."""

    path: Path
    info: MapInfo
    vertices: Vertices
    version: int = MAP_VERSION  # of map.json: 1 has no experiences

    @property
    def trials_dir(self) -> Path:
        return self.path / TRIALS_DIR

    @functools.cached_property
    def experiences(self) -> ExperienceStore:
        """The experiences repeats added (none in a version-1 map, whatever its folder holds)."""
        return ExperienceStore(self.path, self.info.map_id, self.info.num_vertices,
                               read=self.version >= 2)

    def upgrade(self) -> None:
        """Make a version-1 map version 2 (map.json rewritten atomically, nothing else
        changes), before experiences are added to it; the caller holds the map's lock."""
        if self.version >= 2:
            return
        f = self.path / MAP_FILE
        doc = read_json(f, MAP_FORMAT, MAP_VERSION, MapFormatError, "re-create the map")
        doc.pop("sha256", None)
        atomic_write_text(f, dump_json({**doc, "version": MAP_VERSION}))
        object.__setattr__(self, "version", MAP_VERSION)
        # still none: whatever a version-1 map's folder holds is not read but replaced whole
        # by the first experiences added (update_experiences stages the folder anew)
        self.__dict__["experiences"] = ExperienceStore(self.path, self.info.map_id,
                                                       self.info.num_vertices, read=False)

    @functools.cached_property
    def keyframes(self) -> KeyframeStore | None:
        """The keyframes, loaded block by block on demand (None: a map without them)."""
        if not self.info.keyframes:
            return None
        return KeyframeStore(self.path, self.info.keyframes, self.info.map_id,
                             self.info.num_vertices, self.info.keyframe_depths())


def new_map_info(source: dict[str, Any], vertices: Vertices, spacing_m: float,
                 rotation_deg: float) -> MapInfo:
    """A fresh identity for a map about to be written."""
    return MapInfo(
        map_id=str(uuid.uuid4()),
        created_utc=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        source=source,
        vertex_spacing_m=spacing_m,
        vertex_rotation_deg=rotation_deg,
        num_vertices=len(vertices),
        length_m=float(vertices.distance_m[-1]),
    )


def is_map_dir(path: Path) -> bool:
    return (Path(path) / MAP_FILE).is_file()


def refuse_inside_map(out: Path, option: str = "--out") -> None:
    """Refuse an output path inside a vtr map folder (the path or a folder above it holds a
    ``map.json`` of the vtr map format; the path as given and with its links resolved): a map
    is written only by teach and repeat, and a file
    added inside it would be read as part of it, or go with it when it is replaced."""
    p = Path(os.path.abspath(out))
    real = Path(os.path.realpath(out))  # through links: tlink/0002 with tlink -> MAP/trials
    for folder in dict.fromkeys((p, *p.parents, real, *real.parents)):
        try:
            text = read_regular(folder / MAP_FILE, "map document", MAX_DOCUMENT_BYTES,
                                MapFormatError)
        except VtrError:  # no map.json there (or none vtr could read): not a map
            continue
        if f'"{MAP_FORMAT}"'.encode() in text:
            raise OutputExistsError(f"{out}: {option} is inside the vtr map {folder}; write "
                                    "outputs outside the map folder")


def write_map(path: Path, info: MapInfo, vertices: Vertices, force: bool = False,
              keyframes: list[Keyframe] | None = None,
              keyframes_offset_px: float | None = None) -> MapInfo:
    """Write a new map folder at ``path`` atomically (a staged folder renamed into place).

    ``keyframes``: one a vertex, their depths at disparity offset ``keyframes_offset_px``
    (default: the map's, as its reader gives them, so that a map's keyframes written again
    read back the same), recorded as ``keyframes.disparity_offset_px`` when the map has a
    camera. An ``info`` that describes keyframes (``info.keyframes``, e.g. a taught map's)
    needs them: without, map.json would claim a store it has not (docs/FORMAT.md:
    ``keyframes`` is the store, null a map without one), so that is refused.

    An existing map is replaced only with ``force`` (its trials go with it: they belong to the old
    map's identity). A folder that exists and is not a map is never touched unless it is empty.
    The map's lock is held from the check to the swap, so two teaches to one path never both
    succeed and a repeat never writes into a map being replaced.
    """
    if keyframes is None and info.keyframes:
        raise ValueError("info describes keyframes: write them (keyframes=) or none "
                         "(info.keyframes None)")
    with staged_map(path, force) as tmp:
        if keyframes is not None:
            if len(keyframes) != len(vertices):
                raise ValueError("one keyframe per vertex")
            written = write_keyframes(tmp / KEYFRAMES_DIR, keyframes, info.map_id)
            if info.camera is not None:
                written["disparity_offset_px"] = float(
                    info.disparity_offset_px if keyframes_offset_px is None
                    else keyframes_offset_px)
            # what the store does not write itself (e.g. how teach placed the keypoints) stays
            info = replace(info, keyframes={**(info.keyframes or {}), **written})
        finish_map(tmp, info, vertices)
    return info


@contextlib.contextmanager
def staged_map(path: Path, force: bool = False) -> Iterator[Path]:
    """The staged folder of a new map at ``path`` (see ``write_map``), for a writer that fills
    it over time (teach streams its keyframes into it) and ends with ``finish_map``; the lock
    is held and the target checked from the start."""
    path = Path(path)
    if path.is_symlink():
        raise OutputExistsError(f"{path}: is a symbolic link; give the folder itself as --map "
                                "(vtr never replaces a link)")
    path.parent.mkdir(parents=True, exist_ok=True)
    with map_lock(path):
        _check_target(path, force)
        tmp = None
        try:
            with staged_dir(path) as tmp:
                yield tmp
        except OSError as exc:
            raise os_failure(exc, path, tmp) from None


# what to do about the errors a write of a map meets most
_OS_FIX = {errno.ENOSPC: "free space on its disk", errno.EDQUOT: "free space within your quota",
           errno.EACCES: "check the permissions of its folder",
           errno.EPERM: "check the permissions of its folder",
           errno.EROFS: "its file system is read-only: give a --map on a writable one",
           errno.EIO: "the disk reported an I/O error: check it (dmesg)"}


def os_failure(exc: OSError, path: Path, staged: Path | None) -> VtrError:
    """An OSError met while the map at ``path`` was staged (in ``staged``, None before the
    staged folder was made) as one line: its errno's name, the file it names and what to do.
    A file outside the map and its staged folder (the teach log) was being read, not written."""
    code = errno.errorcode.get(exc.errno, f"errno {exc.errno}") if exc.errno else \
        exc.__class__.__name__
    what = f"{code} ({exc.strerror or exc})"
    files = [str(f) for f in (exc.filename, exc.filename2) if f is not None]
    if files and not any(_in_map_area(Path(f), path) for f in files):
        return VtrError(f"{files[0]}: {what} while teaching {path}; nothing was written")
    on = " and ".join(files) if files else \
        f"a file of the staged map {staged or path.parent} (the system named none)"
    fix = _OS_FIX.get(exc.errno, "check free space and permissions")
    return MapFormatError(f"{path}: cannot write the map: {what} on {on}; {fix}")


def _in_map_area(f: Path, path: Path) -> bool:
    """``f`` is the map folder, inside it, its parent or a staged temporary of it."""
    f, path = Path(os.path.abspath(f)), Path(os.path.abspath(path))
    return (f in (path, path.parent) or path in f.parents
            or any(p.parent == path.parent and p.name.startswith(f"{TMP_PREFIX}{path.name}")
                   for p in (f, *f.parents)))


def finish_map(tmp: Path, info: MapInfo, vertices: Vertices) -> None:
    """Write the vertex table, the trials folder and ``map.json`` into a staged map folder."""
    doc = {"format": MAP_FORMAT, "version": MAP_VERSION, **asdict(info)}
    write_table(tmp / VERTICES_FILE, VERTICES_FORMAT, VERTICES_VERSION,
                {"map_id": info.map_id, "rows": len(vertices)}, vertices.frame())
    (tmp / TRIALS_DIR).mkdir()
    atomic_write_text(tmp / MAP_FILE, dump_json(doc))


def _check_target(path: Path, force: bool) -> None:
    """Refuse to write a map over what is at ``path`` (unless ``force`` and it is a map)."""
    if not path.exists():
        return
    if not path.is_dir():
        raise OutputExistsError(f"{path}: exists and is not a folder; choose another --map")
    if is_map_dir(path):
        if not force:
            raise OutputExistsError(
                f"{path}: a vtr map is already there; pass --force to replace it and its trials"
            )
    elif any(path.iterdir()):
        raise OutputExistsError(
            f"{path}: folder is not empty and not a vtr map; choose another --map"
        )


def refuse_links(path: Path) -> None:
    """A map holds no symbolic links: vtr never reads or writes through one out of a map."""
    for dirpath, dirs, files in os.walk(path):
        for name in (*dirs, *files):
            p = Path(dirpath) / name
            if p.is_symlink():
                raise MapFormatError(f"{p}: a symbolic link inside the map; vtr follows no "
                                     "links in a map: replace it with the real file or folder")


def read_map_info(path: Path) -> MapInfo:
    """Read and check ``map.json`` of the map at ``path``."""
    return _read_map_json(path)[1]


def _read_map_json(path: Path) -> tuple[int, MapInfo]:
    """``map.json`` of the map at ``path``, checked: its format version and contents."""
    path = Path(path)
    f = path / MAP_FILE
    if not path.is_dir():
        raise MapFormatError(
            f"{path}: no such map folder; create it with `vtr teach ... --map {path}`"
        )
    if not f.is_file():
        raise MapFormatError(
            f"{path}: not a vtr map (no {MAP_FILE}); create one with `vtr teach ... --map {path}`"
        )
    fix = "re-create the map with `vtr teach`"
    doc = read_json(f, MAP_FORMAT, MAP_VERSION, MapFormatError, fix)
    sc.check_document(doc, MAP_FIELDS, MAP_OPTIONAL, str(f), MapFormatError, fix)
    if doc["version"] < 3 and "log_identity" in doc["source"]:  # a key of version 3
        raise MapFormatError(f"{f}: version {doc['version']} has no source.log_identity "
                             f"(a key of version 3); {fix}")
    if doc.get("camera") is not None:
        sc.check_document(doc["camera"], CAMERA_FIELDS, CAMERA_OPTIONAL, f"{f}: camera",
                          MapFormatError, fix, document=False)
        sc.check_document(doc["camera"]["calibration"], CALIBRATION_FIELDS, CALIBRATION_OPTIONAL,
                          f"{f}: camera.calibration", MapFormatError, fix, document=False)
    if doc.get("keyframes") is not None:
        check_description(f, doc["keyframes"])
    return doc["version"], MapInfo(**{k: doc[k] for k in MapInfo.__dataclass_fields__
                                      if k in doc})


def load_map(path: Path) -> VtrMap:
    """Load and check a whole map (its identity and its vertices)."""
    path = Path(path)
    version, info = _read_map_json(path)
    refuse_links(path)
    f = path / VERTICES_FILE
    meta, frame = read_table(f, VERTICES_FORMAT, VERTICES_VERSION, VERTEX_COLUMNS, MapFormatError,
                             VERTEX_OPTIONAL, VERTEX_META)
    if meta.get("map_id") != info.map_id:
        raise MapFormatError(f"{f}: belongs to another map (map_id differs from {MAP_FILE})")
    if len(frame) != info.num_vertices or len(frame) == 0:
        raise MapFormatError(
            f"{f}: holds {len(frame)} vertices, {MAP_FILE} says {info.num_vertices}; "
            "re-create the map"
        )
    try:
        cols = {c: frame[c].to_numpy(dtype=float) for c in VERTEX_COLUMNS[2:]}
        stamps = frame["stamp_ns"].to_numpy(dtype=np.int64)
        ids = frame["vertex_id"].to_numpy(dtype=np.int64)
    except (ValueError, TypeError):
        raise MapFormatError(f"{f}: damaged (non-numeric values); re-create the map") from None
    if not all(np.all(np.abs(v) <= sc.MAX_NUMBER) for v in cols.values()):  # NaN fails too
        raise MapFormatError(f"{f}: damaged (NaN, infinite or values beyond "
                             f"+-{sc.MAX_NUMBER:g}); re-create the map")
    if np.any((stamps < 0) | (stamps > sc.MAX_STAMP_NS)):
        i = int(np.argmax((stamps < 0) | (stamps > sc.MAX_STAMP_NS)))
        raise MapFormatError(f"{f}: damaged (vertex {i}: stamp_ns {stamps[i]} is outside 0 to "
                             f"{sc.MAX_STAMP_NS}, what a log holds); re-create the map")
    if not np.array_equal(ids, np.arange(len(frame))) or np.any(np.diff(cols["distance_m"]) <= 0):
        raise MapFormatError(f"{f}: damaged (vertex ids or distances out of order)")
    if info.vertex_spacing_m > MAX_FRAME_TRAVEL_M:  # a crafted spacing would lift the bound
        raise MapFormatError(f"{path / MAP_FILE}: vertex_spacing_m {info.vertex_spacing_m:g} "
                             f"is over {MAX_FRAME_TRAVEL_M:g} m, more than teach allows; "
                             "re-create the map")
    gaps = np.diff(cols["distance_m"])
    bound = float(info.vertex_spacing_m) + MAX_FRAME_TRAVEL_M
    if gaps.size and float(gaps.max()) > bound:
        i = int(np.argmax(gaps))
        raise MapFormatError(
            f"{f}: damaged (vertices {i} and {i + 1} lie {gaps[i]:.6g} m apart; teach cuts one "
            f"every {info.vertex_spacing_m:g} m, so no map has a gap over {bound:g} m, its "
            f"spacing plus a frame's travel); re-create the map")
    norms = np.sqrt(cols["qx"] ** 2 + cols["qy"] ** 2 + cols["qz"] ** 2 + cols["qw"] ** 2)
    if np.any(np.abs(norms - 1.0) > 1e-6):
        raise MapFormatError(f"{f}: damaged (quaternions are not unit length)")
    tracked = frame["tracked"].to_numpy(dtype=bool) if "tracked" in frame else None
    vertices = Vertices(stamp_ns=stamps, **cols, tracked=tracked)
    if not math.isclose(float(vertices.distance_m[-1]), float(info.length_m), rel_tol=1e-9):
        raise MapFormatError(f"{f}: path length disagrees with {MAP_FILE}; re-create the map")
    return VtrMap(path, info, vertices, version)
