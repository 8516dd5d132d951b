"""What every log reader shares (:mod:`vtr_cli.logs.reader` for MCAP, :mod:`vtr_cli.logs.bags`
for ROS 1 and rosbag2 sqlite3): a topic, a decoded message, the ROS 2 types, and the checks each
reader makes of a message before and after it decodes it."""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vtr_cli.errors import LimitError, LogError, quoted
from vtr_cli.logs.images import MAX_IMAGE_BYTES
from vtr_cli.logs.messages import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, READ_TYPES


@functools.cache
def ros2_types():
    """rosbags' typestore of ROS 2 Humble: the types of sqlite3 bags that carry no definitions
    (ROS 2 Humble writes none), the shape ROS 1 messages are migrated to, and the standard
    definitions :func:`check_shape` holds messages to (rosbags loads only when a log needs it)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


# The largest payload a message of each type may have, checked before it is decoded (a decoded
# array of floats takes ~30 bytes an element): the largest image vtr accepts, a CameraInfo with
# OpenCV's largest distortion model (~ 700 bytes) with room for long frame names; other types.
MAX_MESSAGE_BYTES = {IMAGE: MAX_IMAGE_BYTES + 65536, COMPRESSED_IMAGE: MAX_IMAGE_BYTES + 65536,
                     CAMERA_INFO: 65536}
MAX_OTHER_MESSAGE_BYTES = 16 * 2**20
# the fix a damaged file's error suggests, by storage: re-recording, or a tool of its format that
# vtr does not install (vtr reads around a corrupt message, not a damaged chunk or index), named
# as that tool's and, when it ships apart from ROS, where to get it
REPAIR_FIX = {
    "ros1": "re-record it, or repair it with ROS 1's `rosbag reindex`",
    "sqlite3": "re-record it, or recover the database with the sqlite3 tool's `.recover`",
    "mcap": "re-record it, or recover what is readable with `mcap recover` of the mcap CLI (a "
            "separate download: https://mcap.dev/guides/cli)"}

def skip_corrupt(log: Any, topic: str, log_time_ns: int, exc: BaseException) -> None:
    """A message whose payload does not decode: counted in ``log.skipped`` and left out, or,
    when ``log.strict``, the error that stops the read."""
    if log.strict:
        raise LogError(f"{log.path}: {topic} message at log time {log_time_ns} ns is corrupt "
                       f"({exc.__class__.__name__}); run without --strict to skip corrupt "
                       "messages") from None
    log.skipped += 1


def check_message_size(path: Path, topic: str, log_time_ns: int, type_name: str,
                       n_bytes: int) -> None:
    """Refuse a payload larger than any valid message of its type (before it is decoded)."""
    limit = MAX_MESSAGE_BYTES.get(type_name, MAX_OTHER_MESSAGE_BYTES)
    if n_bytes > limit:
        raise LimitError(f"{path}: {topic} message at log time {log_time_ns} ns: {n_bytes} bytes "
                         f"exceed vtr's limit of {limit} bytes for a {type_name or 'message'}; "
                         "the log is damaged or crafted")


def _lacks(msg: Any, type_name: str) -> str | None:
    """The first field (a dotted path) of ``type_name``'s ROS 2 Humble definition that the
    decoded ``msg`` lacks, nested types and the first element of arrays included; None."""
    from rosbags.interfaces import Nodetype

    for name, (node, spec) in ros2_types().fielddefs[type_name][1]:
        if not hasattr(msg, name):
            return name
        value = getattr(msg, name)
        if node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            node, spec = spec[0]
            value = value[0] if isinstance(value, (list, tuple)) and value else None
        if node == Nodetype.NAME and value is not None and (inner := _lacks(value, spec)):
            return f"{name}.{inner}"
    return None


def check_shape(path: Path, topic: str, type_name: str, msg: Any, checked: set) -> None:
    """Refuse a message of a type whose fields vtr reads (:data:`READ_TYPES`) whose log defines
    that type without one of its standard fields (checked once a topic, ``checked`` keeping
    which): the reading code would meet the missing field deep inside."""
    if topic in checked or type_name not in READ_TYPES:
        return
    if (missing := _lacks(msg, type_name)) is not None:
        raise LogError(f"{path}: {quoted(topic)} is a {type_name} defined without its field "
                       f"{missing}; vtr reads the standard definition (ROS 2 Humble's): "
                       "re-record the topic with the standard message")
    checked.add(topic)


# ROS 2 names (topics, and the package/msg/Type names of types) are at most 255 characters
# (rmw's RMW_TOPIC_MAX_NAME_LENGTH); a longer one is crafted, and would fill every error line
# that lists the log's topics
MAX_NAME_CHARS = 255


def checked_topics(path: Path, topics: Iterable[TopicInfo]) -> list[TopicInfo]:
    """``topics`` sorted, each name and type checked against :data:`MAX_NAME_CHARS`."""
    out = sorted(topics)
    for t in out:
        for what, value in (("topic name", t.name), ("type of " + quoted(t.name), t.type)):
            if len(value) > MAX_NAME_CHARS:
                raise LogError(f"{path}: {what} {quoted(value)} is {len(value)} characters; a "
                               f"ROS name has at most {MAX_NAME_CHARS}: the log is damaged or "
                               "crafted")
    return out


@dataclass(frozen=True, order=True)
class TopicInfo:
    """A topic of a log: its name, message type and message count."""

    name: str
    type: str
    count: int


@dataclass(frozen=True)
class LogMessage:
    """One decoded message: topic, type, log time (ns) and the decoded ROS message."""

    topic: str
    type: str
    log_time_ns: int
    msg: Any
