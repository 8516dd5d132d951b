"""Writing ROS 2 logs in MCAP: a ``.mcap`` file, or a rosbag2 folder (metadata.yaml + .mcap).

The log is written to a temporary file and renamed into place when closed, so an interrupted
recording never leaves a half-written log under the final name.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
import yaml
from mcap_ros2.writer import Writer

from vtr_cli.errors import OutputExistsError
from vtr_cli.logs import messages as m
from vtr_cli.logs.images import encode_compressed, encode_mono8
from vtr_cli.store.atomic import (
    FILE_MODE,
    check_replaceable,
    fsync_dir,
    remove_dead_temps,
    staged_dir,
    temp_prefix,
)
from vtr_cli.store.mapstore import refuse_inside_map


def _quat_dict(q) -> dict:
    x, y, z, w = (float(v) for v in q)
    return {"x": x, "y": y, "z": z, "w": w}


def _vec(v) -> dict:
    x, y, z = (float(c) for c in v)
    return {"x": x, "y": y, "z": z}


def camera_info_fields(width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                       tx: float = 0.0) -> dict:
    """CameraInfo fields (no header) of a rectified pinhole camera; ``tx = -fx * baseline``
    for the right camera."""
    return {
        "height": height, "width": width, "distortion_model": "plumb_bob", "d": [0.0] * 5,
        "k": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "p": [fx, 0.0, cx, tx, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        "binning_x": 0, "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    }


def _log_file(p: Path) -> bool:
    """A file of a rosbag2 log folder vtr writes (an existing ``--out DIR/`` that holds only
    these is replaced whole)."""
    return p.name == "metadata.yaml" or p.suffix == ".mcap"


class LogWriter:
    """Writes typed ROS 2 messages to a new log; use as a context manager."""

    def __init__(self, out: Path, force: bool = False, jpeg_quality: int = 90):
        out = Path(out)
        refuse_inside_map(out)
        self.folder = out if (str(out).endswith(os.sep) or out.suffix != ".mcap") else None
        self.final = (out / f"{out.name}.mcap") if self.folder else out
        target = self.folder or self.final
        if target.exists() and not force:
            raise OutputExistsError(f"{target}: exists; pass --force to overwrite it")
        if self.folder and os.path.lexists(self.folder):
            check_replaceable(self.folder, _log_file, "a rosbag2 log folder",
                              "give a new folder or OUT.mcap as --out")
        # the temp file lies beside the file, or beside the folder (which is staged whole at
        # close, so --force replaces an old log folder rather than adding to it)
        where = self.final.parent if self.folder is None else self.folder.parent
        # the folders made for the log, removed again if it is never finished
        self._made = [p for p in (where, *where.parents) if not p.exists()][::-1]
        where.mkdir(parents=True, exist_ok=True)
        remove_dead_temps(where, self.final.name, ".mcap")
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix(self.final.name), suffix=".mcap",
                                   dir=where)
        self._tmp = Path(tmp)
        self._file = os.fdopen(fd, "wb")
        self._writer = Writer(self._file)
        self._schemas = {name: self._writer.register_msgdef(name, text)
                         for name, text in m.MSGDEFS.items()}
        self._counts: Counter[tuple[str, str]] = Counter()
        self._t0: int | None = None
        self._t1 = 0
        self._result: Path | None = None
        self.jpeg_quality = jpeg_quality

    def add_type(self, type_name: str, msgdef: str) -> None:
        """Register a message type beyond vtr's own (``ros2msg`` text with its dependencies
        appended), for copying another log's topics."""
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_msgdef(type_name, msgdef)

    def register(self, msgdefs: dict[str, str]) -> None:
        """Message definitions (ros2msg text) beyond vtr's own, for :meth:`write` (an export)."""
        for name, text in msgdefs.items():
            if name not in self._schemas:
                self._schemas[name] = self._writer.register_msgdef(name, text)

    def write(self, topic: str, type_name: str, stamp_ns: int, fields: dict) -> None:
        """Write one message (fields as a dict) with log time ``stamp_ns``."""
        self._writer.write_message(topic, self._schemas[type_name], fields, log_time=stamp_ns,
                                   publish_time=stamp_ns)
        self._counts[(topic, type_name)] += 1
        self._t0 = stamp_ns if self._t0 is None else min(self._t0, stamp_ns)
        self._t1 = max(self._t1, stamp_ns)

    def image(self, topic: str, stamp_ns: int, frame_id: str, img: np.ndarray,
              compressed: str | None = None) -> None:
        """A mono8 Image on ``topic``, or a CompressedImage on ``topic/compressed``."""
        if compressed:
            fields = encode_compressed(img, compressed, self.jpeg_quality)
            self.write(f"{topic}/compressed", m.COMPRESSED_IMAGE, stamp_ns,
                       {"header": m.header(stamp_ns, frame_id), **fields})
        else:
            self.write(topic, m.IMAGE, stamp_ns,
                       {"header": m.header(stamp_ns, frame_id), **encode_mono8(img)})

    def camera_info(self, topic: str, stamp_ns: int, frame_id: str, fields: dict) -> None:
        self.write(topic, m.CAMERA_INFO, stamp_ns, {"header": m.header(stamp_ns, frame_id),
                                                    **fields})

    def pose(self, topic: str, stamp_ns: int, frame_id: str, xyz, quat_xyzw) -> None:
        self.write(topic, m.POSE_STAMPED, stamp_ns, {
            "header": m.header(stamp_ns, frame_id),
            "pose": {"position": _vec(xyz), "orientation": _quat_dict(quat_xyzw)}})

    def odometry(self, topic: str, stamp_ns: int, frame_id: str, child: str, xyz, quat_xyzw,
                 linear, angular) -> None:
        cov = [0.0] * 36
        self.write(topic, m.ODOMETRY, stamp_ns, {
            "header": m.header(stamp_ns, frame_id), "child_frame_id": child,
            "pose": {"pose": {"position": _vec(xyz), "orientation": _quat_dict(quat_xyzw)},
                     "covariance": cov},
            "twist": {"twist": {"linear": _vec(linear), "angular": _vec(angular)},
                      "covariance": cov}})

    def twist(self, topic: str, stamp_ns: int, linear, angular) -> None:
        self.write(topic, m.TWIST, stamp_ns, {"linear": _vec(linear), "angular": _vec(angular)})

    def metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record (string keys and values), e.g. what produced the log."""
        self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def tf_static(self, stamp_ns: int, transforms: list[tuple[str, str, tuple, tuple]]) -> None:
        """``/tf_static``: (parent, child, translation xyz, rotation xyzw) for each transform."""
        self.write("/tf_static", m.TF_MESSAGE, stamp_ns, {"transforms": [
            {"header": m.header(stamp_ns, parent), "child_frame_id": child,
             "transform": {"translation": _vec(t), "rotation": _quat_dict(q)}}
            for parent, child, t, q in transforms]})

    def close(self) -> Path:
        """Finish the file, move it into place (and write metadata.yaml); return the log path."""
        if self._result is not None:
            return self._result
        self._writer.finish()  # writes the summary and footer, but leaves our file open
        self._file.flush()  # everything on disk before the rename makes it visible
        os.fsync(self._file.fileno())
        self._file.close()
        os.chmod(self._tmp, FILE_MODE)
        if self.folder:
            with staged_dir(self.folder) as staged:
                os.replace(self._tmp, staged / self.final.name)
                (staged / "metadata.yaml").write_text(self._metadata())
        else:
            os.replace(self._tmp, self.final)
            fsync_dir(self.final.parent)  # the rename itself survives a power cut
        self._result = self.folder or self.final
        return self._result

    def abort(self) -> None:
        with contextlib.suppress(OSError):
            self._file.close()
        with contextlib.suppress(FileNotFoundError):
            self._tmp.unlink()
        for folder in reversed(self._made):  # a failed `--out DIR/` leaves no DIR behind
            with contextlib.suppress(OSError):
                folder.rmdir()

    def _metadata(self) -> str:
        t0 = self._t0 or 0
        duration = {"nanoseconds": self._t1 - t0}
        start = {"nanoseconds_since_epoch": t0}
        total = sum(self._counts.values())
        info = {"rosbag2_bagfile_information": {
            "version": 5, "storage_identifier": "mcap", "duration": dict(duration),
            "starting_time": dict(start), "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t, "type": ty, "serialization_format": "cdr",
                                    "offered_qos_profiles": ""}, "message_count": n}
                for (t, ty), n in sorted(self._counts.items())],
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.final.name],
            "files": [{"path": self.final.name, "starting_time": start, "duration": duration,
                       "message_count": total}],
        }}
        return yaml.safe_dump(info, sort_keys=False)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
