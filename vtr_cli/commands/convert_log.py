"""``vtr convert log LOG --out OUT.mcap``: any log vtr reads (ROS 1 bag, rosbag2 sqlite3, a split
bag) as one ROS 2 MCAP file, every topic kept, so MCAP tools (Foxglove, ``mcap``, ``ros2 bag``)
and vtr's fast path read it.

Messages are read with vtr's readers (the same checks and error rules as ``info`` and
``teach``); ROS 1 messages come out in their ROS 2 shape (:mod:`vtr_cli.logs.bags`) and are
written with the ROS 2 Humble definition of their type, or, for a type Humble does not have, the
definition the bag carries.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vtr_cli.errors import LogError, OutputExistsError, listed
from vtr_cli.logs.bags import ROS2_TYPES
from vtr_cli.logs.reader import open_log
from vtr_cli.logs.writer import LogWriter

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ConvertLogConfig:
    source: Path
    out: Path
    force: bool = False
    strict: bool = False  # stop at the first corrupt message instead of leaving it out


@dataclass(frozen=True)
class ConvertLogResult:
    log: str
    source: str
    source_storage: str
    messages: int
    topics: int
    left_out_topics: list[str]  # types with no ROS 2 definition to write them with
    skipped_messages: int  # corrupt messages of the source, left out
    wall_time_s: float

    @property
    def degraded(self) -> bool:
        """Corrupt messages or whole topics were left out (exit 3)."""
        return bool(self.degraded_causes)

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def degraded_causes(self) -> list[str]:
        """What of the source is not in the output (a degraded finish, exit 3); empty: all."""
        causes = []
        if self.skipped_messages:
            causes.append(f"{self.skipped_messages} corrupt messages skipped (of {self.source})")
        if self.left_out_topics:
            causes.append(f"{len(self.left_out_topics)} topics left out, no ROS 2 definition of "
                          f"their type: {listed(self.left_out_topics)}")
        return causes


def _msgdef(stores: list, type_name: str) -> str | None:
    """The ``ros2msg`` text (dependencies appended) of a type, from the first store knowing it."""
    for store in stores:
        if type_name in store.fielddefs:
            return store.generate_msgdef(type_name, ros_version=2)[0]
    return None


def _fields(msg):
    """A decoded message as what the MCAP writer takes: rosbags' dataclasses as dicts, their
    numpy arrays as bytes (uint8) or lists; the mcap decoder's objects as they are."""
    if dataclasses.is_dataclass(msg):
        return {f.name: _fields(getattr(msg, f.name)) for f in dataclasses.fields(msg)}
    if isinstance(msg, np.ndarray):
        return msg.tobytes() if msg.dtype == np.uint8 else msg.tolist()
    if isinstance(msg, list):
        return [_fields(m) for m in msg]
    return msg


def _same_file(a: Path, b: Path) -> bool:
    """``a`` and ``b`` are one file (device, inode): a hard link, or the other spelling of a
    name on a case-insensitive file system, whose real paths differ."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them is not there (yet)
        return False


def refuse_own_input(out: Path, log) -> None:
    """Refuse an ``--out`` that is one of ``log``'s files or its folder, inside that folder,
    or a folder holding them (``--force`` would replace that folder whole), links followed and
    other names of the same file too: the conversion would write over what it reads."""
    target = os.path.realpath(out)
    for src in dict.fromkeys((log.path, *log.files)):
        real = os.path.realpath(src)
        if real == target or _same_file(src, out):
            raise OutputExistsError(f"{out}: is the input {src} (the same file or folder); "
                                    "give another --out")
        if real.startswith(target.rstrip(os.sep) + os.sep):
            raise OutputExistsError(f"{out}: holds the input {src}, and --force replaces that "
                                    "folder whole; give another --out")
    if os.path.isdir(log.path) and target.startswith(os.path.realpath(log.path) + os.sep):
        # a rosbag2 folder's metadata.yaml is as much the input as its parts
        raise OutputExistsError(f"{out}: is inside the input folder {log.path}; give an --out "
                                "outside it")


def convert_log(cfg: ConvertLogConfig) -> ConvertLogResult:
    """Copy every topic of ``cfg.source`` into one MCAP file (written atomically)."""
    t0 = time.perf_counter()
    log = open_log(cfg.source, cfg.strict)
    refuse_own_input(cfg.out, log)
    stores = [ROS2_TYPES] + [p.typestore for p in getattr(log, "parts", [log])
                             if hasattr(p, "typestore")]
    defs = {t.type: _msgdef(stores, t.type) for t in log.topics()}
    kept = [t.name for t in log.topics() if defs[t.type] is not None]
    left_out = sorted(t.name for t in log.topics() if defs[t.type] is None)
    if not kept:
        raise LogError(f"{log.path}: no topic of a type with a ROS 2 definition; nothing to "
                       "convert")
    n = 0
    with LogWriter(cfg.out, force=cfg.force) as out:
        for type_name in {log.topic_type(t) for t in kept}:
            out.add_type(type_name, defs[type_name])
        for m in log.messages(kept):
            try:
                out.write(m.topic, m.type, m.log_time_ns, _fields(m.msg))
            except (ValueError, TypeError, KeyError, AttributeError, OverflowError) as exc:
                raise LogError(f"{log.path}: {m.topic} message at log time {m.log_time_ns} ns "
                               f"does not fit its ROS 2 definition ({exc}); nothing written"
                               ) from None
            n += 1
    return ConvertLogResult(str(out.close()), str(log.path), log.storage, n, len(kept), left_out,
                            log.skipped, time.perf_counter() - t0)
