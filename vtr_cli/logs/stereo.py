"""Finding the stereo pair in a log, its calibration, and streaming time-paired rectified frames.

Detected layouts (left/right swapped by name): ``.../left|right/image_raw``, ``image_rect``,
``image_rect_color`` (ZED), RealSense ``.../infra1|infra2/image_rect_raw``, T265
``fisheye1|fisheye2``, EuRoC ``/cam0|cam1/image_raw``, each also as ``<image>/compressed``.
Rectified topics are preferred to raw ones, uncompressed to compressed.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vtr_cli.errors import CalibrationError, LimitError, LogError, listed
from vtr_cli.logs.calib import Rectifier, camchain_topics, from_camera_infos, load_calibration
from vtr_cli.logs.images import (
    MAX_DISTORTION_COEFFS,
    check_image_size,
    decode_image_message,
)
from vtr_cli.logs.messages import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, stamp_ns
from vtr_cli.logs.reader import Log
from vtr_cli.model.camera import StereoCalibration

log = logging.getLogger(__name__)

IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)
_SWAPS = (("left", "right"), ("infra1", "infra2"), ("fisheye1", "fisheye2"), ("cam0", "cam1"))
DEFAULT_PAIR_TOLERANCE_NS = 10_000_000
# frames of one camera waiting for their partner: more means the other camera's clock is that
# many frames away (2 s at 30 Hz), and they would never pair; the oldest is given up
MAX_PENDING_FRAMES = 60
# the distortion models OpenCV knows: none, fisheye / equidistant (4), plumb_bob (5),
# rational_polynomial (8), thin prism (12), tilted (14)
DISTORTION_LENGTHS = (0, 4, 5, 8, 12, MAX_DISTORTION_COEFFS)
_MODELS = ", ".join(map(str, DISTORTION_LENGTHS))


@dataclass(frozen=True)
class StereoOptions:
    """How to choose the stereo pair and its calibration (the --left ... --baseline options)."""

    left: str | None = None
    right: str | None = None
    left_info: str | None = None
    right_info: str | None = None
    calib: tuple[Path, ...] = ()
    baseline_m: float | None = None
    strict: bool = False  # stop at the first corrupt message instead of skipping it
    rectified_fov_deg: float | None = None  # fisheye pairs: the rectified field of view


@dataclass(frozen=True)
class StereoTopics:
    """The chosen left/right image topics and their CameraInfo topics (None: not in the log)."""

    left: str
    right: str
    left_info: str | None
    right_info: str | None
    image_type: str

    @property
    def rectified(self) -> bool:
        """The images are already rectified (``image_rect*`` topics, also ``/compressed``)."""
        name = self.left.removesuffix("/compressed").rsplit("/", 1)[-1]
        return "rect" in name


def camera_info_topic(image_topic: str) -> str:
    """The CameraInfo topic of ``/ns/image_raw[/compressed]`` -> ``/ns/camera_info``."""
    parts = image_topic.rstrip("/").split("/")
    if parts[-1] == "compressed":
        parts = parts[:-1]
    return "/".join(parts[:-1]) + "/camera_info"


def _partner(topic: str) -> str | None:
    parts = topic.split("/")
    for i, p in enumerate(parts):
        for a, b in _SWAPS:
            if p == a:
                return "/".join(parts[:i] + [b] + parts[i + 1:])
    return None


def detect_stereo(log_: Log, left: str | None = None, right: str | None = None,
                  left_info: str | None = None, right_info: str | None = None) -> StereoTopics:
    """Choose the stereo pair (or check the user's choice) and find its CameraInfo topics."""
    topics = {t.name: t for t in log_.topics()}
    images = {n: t for n, t in topics.items() if t.type in IMAGE_TYPES}
    there = listed(f"{n} ({t.type})" for n, t in sorted(topics.items())) or "none"
    if left or right:
        for name, opt in ((left, "--left"), (right, "--right")):
            if not name:
                raise LogError(f"{log_.path}: give both --left and --right")
            if name not in topics:
                raise LogError(f"{log_.path}: no topic {name} ({opt}); topics there: {there}")
            if name not in images:
                raise LogError(f"{log_.path}: {name} is {topics[name].type}, not an image topic")
        pair = (left, right)
    else:
        pairs = [(n, _partner(n)) for n in images if _partner(n) in images]
        if not pairs:
            raise LogError(f"{log_.path}: no stereo image pair found; topics there: {there}; "
                           "choose with --left/--right")

        def rank(p: tuple[str, str]) -> tuple:
            return ("rect" not in p[0], images[p[0]].type == COMPRESSED_IMAGE, p[0])

        pair = min(pairs, key=rank)
    if images[pair[0]].type != images[pair[1]].type:
        raise LogError(f"{log_.path}: {pair[0]} and {pair[1]} differ in type")
    infos = []
    for img, given in zip(pair, (left_info, right_info), strict=True):
        name = given or camera_info_topic(img)
        if given and topics.get(given) is None:
            raise LogError(f"{log_.path}: no topic {given}; topics there: {there}")
        infos.append(name if name in topics and topics[name].type == CAMERA_INFO else None)
    chosen = StereoTopics(pair[0], pair[1], infos[0], infos[1], images[pair[0]].type)
    log.info("stereo pair: %s + %s (CameraInfo: %s, %s)", chosen.left, chosen.right,
             chosen.left_info or "none", chosen.right_info or "none")
    return chosen


def _first_image_size(log_: Log, topics: StereoTopics) -> tuple[int, int, str]:
    for m in log_.messages([topics.left]):
        img = decode_image_message(m.msg, m.type, f"{log_.path}: {topics.left}")
        enc = getattr(m.msg, "format" if m.type == COMPRESSED_IMAGE else "encoding", "?")
        return img.shape[1], img.shape[0], enc
    raise LogError(f"{log_.path}: {topics.left} has no messages")


def resolve_calibration(log_: Log, topics: StereoTopics, calib: list[Path] | None = None,
                        baseline_m: float | None = None,
                        fov_deg: float | None = None) -> StereoCalibration:
    """The pair's calibration: ``--calib`` files, else the log's CameraInfo; ``--baseline`` wins;
    ``fov_deg`` (``--rectified-fov``): a fisheye pair's rectified field of view."""
    width, height, _ = _first_image_size(log_, topics)
    if calib:
        cal = read_calibration(list(calib), width, height, baseline_m, fov_deg)
    else:
        if topics.left_info is None or topics.right_info is None:
            missing = camera_info_topic(topics.left) if topics.left_info is None \
                else camera_info_topic(topics.right)
            raise CalibrationError(
                f"{log_.path}: no CameraInfo for {topics.left} / {topics.right} (looked for "
                f"{missing}); give the calibration with --calib FILE")
        first: dict[str, object] = {}
        for m in log_.messages([topics.left_info, topics.right_info]):
            first.setdefault(m.topic, m.msg)
            if len(first) == 2:
                break
        if len(first) < 2:
            raise CalibrationError(f"{log_.path}: CameraInfo topics hold no messages; "
                                   "give the calibration with --calib FILE")
        for topic in (topics.left_info, topics.right_info):
            check_camera_info(first[topic], f"{log_.path}: {topic}")
        try:
            cal = from_camera_infos(first[topics.left_info], first[topics.right_info],
                                    topics.left_info, topics.right_info, topics.rectified,
                                    baseline_m, fov_deg)
        except CalibrationError as exc:  # it names the topic: add the log
            raise CalibrationError(f"{log_.path}: {exc}") from None
        except (AttributeError, TypeError, ValueError) as exc:  # damaged message definition
            raise CalibrationError(f"{log_.path}: {topics.left_info}: not a standard "
                                   f"sensor_msgs/CameraInfo ({exc}); give --calib FILE") from None
    if (cal.width, cal.height) not in ((width, height), (0, 0)):
        raise CalibrationError(f"{cal.source}: calibration is for {cal.width}x{cal.height}, the "
                               f"images of {topics.left} are {width}x{height}")
    return cal


def read_calibration(files: list[Path], width: int = 0, height: int = 0,
                     baseline_m: float | None = None,
                     fov_deg: float | None = None) -> StereoCalibration:
    """``load_calibration`` with every failure of a bad file a CalibrationError naming it (a
    value like ``image_width: 640px``, a singular pose, a distortion model of no known size)."""
    names = ", ".join(str(f) for f in files)
    try:
        cal = load_calibration(files, width, height, baseline_m, fov_deg)
    except (ValueError, TypeError, OverflowError, cv2.error, np.linalg.LinAlgError) as exc:
        why = str(exc).strip().splitlines()[-1][:120] if str(exc).strip() else ""
        raise CalibrationError(f"{names}: not a calibration vtr can use "
                               f"({exc.__class__.__name__}{': ' + why if why else ''})") from None
    for cam in (cal.left, cal.right):
        if cam is not None and np.asarray(cam.D).size not in DISTORTION_LENGTHS:
            raise CalibrationError(f"{names}: {np.asarray(cam.D).size} distortion coefficients "
                                   f"fit no model ({_MODELS})")
    if (cal.width or width) <= 0 or (cal.height or height) <= 0:
        raise CalibrationError(f"{names}: calibration without an image size")
    return cal


def check_camera_info(msg, where: str) -> None:
    """A CameraInfo vtr can use: a real size, a known number of distortion coefficients,
    finite matrices (else a one-line error, not an OpenCV failure later)."""
    try:
        width, height = int(msg.width), int(msg.height)
        d = np.asarray(msg.d, dtype=float)
        mats = [np.asarray(v, dtype=float) for v in (msg.k, msg.r, msg.p)]
    except (AttributeError, TypeError, ValueError, OverflowError) as exc:
        raise CalibrationError(f"{where}: not a standard sensor_msgs/CameraInfo ({exc}); "
                               "give --calib FILE") from None
    if width <= 0 or height <= 0:
        raise CalibrationError(f"{where}: CameraInfo of size {width}x{height} (uncalibrated); "
                               "give the calibration with --calib FILE")
    check_image_size(width, height, where)
    if d.size > MAX_DISTORTION_COEFFS:
        raise LimitError(f"{where}: {d.size} distortion coefficients exceed vtr's limit of "
                         f"{MAX_DISTORTION_COEFFS} (OpenCV's largest model)")
    if d.size not in DISTORTION_LENGTHS:
        raise CalibrationError(f"{where}: {d.size} distortion coefficients fit no model "
                               f"({_MODELS}); give the calibration with --calib FILE")
    shapes_ok = [a.size for a in mats] == [9, 9, 12]
    if not shapes_ok or not all(np.all(np.isfinite(a)) for a in (d, *mats)):
        raise CalibrationError(f"{where}: CameraInfo K, R, P not finite 3x3, 3x3, 3x4 matrices; "
                               "give the calibration with --calib FILE")


def choose_stereo(log_: Log, options: StereoOptions) -> tuple[StereoTopics, StereoCalibration]:
    """The stereo pair of a log and its calibration, as the user's options ask."""
    o = options
    left, right = o.left, o.right
    named = camchain_topics(o.calib) if o.calib and not (left or right) else None
    if named and all(named):  # a Kalibr camchain names its images; take them when logged
        there = {t.name for t in log_.topics()}
        if all(n in there for n in named):
            left, right = named
        else:
            log.info("%s names %s + %s, not in the log: detecting the pair", o.calib[0], *named)
    topics = detect_stereo(log_, left, right, o.left_info, o.right_info)
    return topics, resolve_calibration(log_, topics, list(o.calib) or None, o.baseline_m,
                                       o.rectified_fov_deg)


@dataclass
class PairStats:
    """How pairing went: pairs made, frames left without a partner, pairs with a corrupt image."""

    pairs: int = 0
    unpaired_left: int = 0
    unpaired_right: int = 0
    corrupt: int = 0


def pair_messages(log_: Log, topics: StereoTopics, tolerance_ns: int, stats: PairStats,
                  one_camera_info: bool = False) -> Iterator[tuple[int, object, object]]:
    """(left stamp, left message, right message) of frames whose header stamps agree within
    ``tolerance_ns``; a frame whose partner never comes is counted in ``stats``, never paired
    with another. Only a few frames are held at a time. With ``one_camera_info`` the pair's
    CameraInfo messages are read alongside (the same chunks) and a LogError names the first
    that differs from its topic's first (:func:`camera_info_key`)."""
    infos = [t for t in (topics.left_info, topics.right_info) if t] if one_camera_info else []
    first_info: dict[str, tuple] = {}
    queues: dict[str, deque] = {topics.left: deque(), topics.right: deque()}
    other = {topics.left: topics.right, topics.right: topics.left}

    def unpaired(topic: str) -> None:
        if topic == topics.left:
            stats.unpaired_left += 1
        else:
            stats.unpaired_right += 1

    for m in log_.messages([topics.left, topics.right, *infos]):
        if m.topic not in queues:  # a CameraInfo
            if first_info.setdefault(m.topic, key := camera_info_key(m, log_.path)) != key:
                raise LogError(f"{log_.path}: {m.topic} changes at log time {m.log_time_ns} ns "
                               "(another size, distortion, K, R or P than its first message): "
                               "the pair is rectified with one calibration; cut the log there, "
                               "or give --calib FILE")
            continue
        t = image_stamp_ns(m, log_.path)
        mine, theirs = queues[m.topic], queues[other[m.topic]]
        # drop partner frames too old to ever pair with this or a later frame
        while theirs and theirs[0][0] < t - tolerance_ns:
            theirs.popleft()
            unpaired(other[m.topic])
        if theirs and abs(theirs[0][0] - t) <= tolerance_ns:
            t2, msg2 = theirs.popleft()
            stats.pairs += 1
            if m.topic == topics.left:
                yield t, m.msg, msg2
            else:
                yield t2, msg2, m.msg
        else:
            mine.append((t, m.msg))
            if len(mine) > MAX_PENDING_FRAMES:  # the memory stays bounded: give one up
                mine.popleft()
                unpaired(m.topic)
    for topic, q in queues.items():
        for _ in q:
            unpaired(topic)


def camera_info_key(m, path: Path) -> tuple:
    """What of a CameraInfo message rectification uses (size, distortion model and
    coefficients, K, R, P), to compare messages by; a LogError if it is not a CameraInfo."""
    msg = m.msg
    try:
        return (int(msg.width), int(msg.height), str(msg.distortion_model),
                *(tuple(np.asarray(v, dtype=float).ravel()) for v in (msg.d, msg.k, msg.r, msg.p)))
    except (AttributeError, TypeError, ValueError, OverflowError) as exc:
        raise LogError(f"{path}: {m.topic} at log time {m.log_time_ns} ns: not a standard "
                       f"sensor_msgs/CameraInfo ({exc})") from None


def image_stamp_ns(m, path: Path) -> int:
    """The header stamp (ns) of an image message; a LogError if it has no std_msgs header."""
    try:
        return stamp_ns(m.msg.header)
    except (AttributeError, TypeError, ValueError) as exc:
        raise LogError(f"{path}: {m.topic}: not a standard sensor_msgs/"
                       f"{m.type.rsplit('/', 1)[-1]} (no header stamp: {exc}); re-record the "
                       "log with standard messages") from None


def check_paired(log_: Log, topics: StereoTopics, stats: PairStats) -> None:
    """An error when no left and right frame ever paired (the stamps never agree)."""
    if stats.pairs == 0 and (stats.unpaired_left or stats.unpaired_right):
        raise LogError(
            f"{log_.path}: {topics.left} and {topics.right} never pair: no two header stamps "
            f"within {DEFAULT_PAIR_TOLERANCE_NS / 1e6:g} ms ({stats.unpaired_left} left, "
            f"{stats.unpaired_right} right frames); the cameras must be triggered together "
            "(or give the right topics with --left/--right)")


@dataclass(frozen=True)
class StereoFrame:
    """A rectified grayscale stereo pair and its (left) header stamp in ns."""

    stamp_ns: int
    left: np.ndarray
    right: np.ndarray


@dataclass
class StereoStream:
    """Streams time-paired, decoded, rectified stereo frames of a log.

    Left and right are paired by header stamp within ``tolerance_ns``; a frame whose partner
    never comes is counted in :attr:`stats`, never paired with another one.
    """

    log: Log
    topics: StereoTopics
    calibration: StereoCalibration
    tolerance_ns: int = DEFAULT_PAIR_TOLERANCE_NS
    stats: PairStats = field(default_factory=PairStats)
    one_camera_info: bool = False  # refuse a log whose CameraInfo changes (pair_messages)

    def __post_init__(self) -> None:
        self._rectify = Rectifier(self.calibration)

    def __iter__(self) -> Iterator[StereoFrame]:
        for t, lm, rm in self.pairs():
            frame = self.decode(t, lm, rm)
            if frame is not None:
                yield frame

    def pairs(self) -> Iterator[tuple[int, object, object]]:
        """The paired, still encoded messages (decode them with :meth:`decode`, in any thread)."""
        return pair_messages(self.log, self.topics, self.tolerance_ns, self.stats,
                             self.one_camera_info)

    def decode(self, t: int, lm, rm) -> StereoFrame | None:
        """Decode and rectify one pair of messages. A pair with a corrupt image is counted in
        ``stats.corrupt`` and gives None (the caller goes on without it), or, with a strict
        log, is an error; images that decode but do not fit the calibration are an error."""
        where = f"{self.log.path}: {self.topics.left} @ {t} ns"
        try:
            left = decode_image_message(lm, self.topics.image_type, where)
            right = decode_image_message(rm, self.topics.image_type, where.replace(
                self.topics.left, self.topics.right))
        except LimitError:
            raise  # not a corrupt frame to skip: the log is crafted or broken
        except LogError:
            if self.log.strict:
                raise
            self.stats.corrupt += 1
            return None
        if left.shape != right.shape:
            (lh, lw), (rh, rw) = left.shape, right.shape
            raise LogError(f"{where}: left and right images differ in size "
                           f"({lw}x{lh} vs {rw}x{rh})")
        if (left.shape[1], left.shape[0]) != (self.calibration.width, self.calibration.height) \
                and self.calibration.width:
            raise LogError(f"{where}: image size {left.shape[1]}x{left.shape[0]} differs from the "
                           f"calibration's {self.calibration.width}x{self.calibration.height}")
        lr, rr = self._rectify(left, right)
        return StereoFrame(t, lr, rr)
