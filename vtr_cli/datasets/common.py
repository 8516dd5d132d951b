"""What every dataset conversion shares (``vtr convert kitti|euroc``, KITTI raw drives): the
config and result, the frames kept, and the bounded reading of a dataset's text and image files.

Ground-truth poses are of ``base_link`` in ``world`` (REP 103 axes).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from vtr_cli.errors import LogError
from vtr_cli.geometry import quat_from_matrix
from vtr_cli.logs.images import MAX_IMAGE_BYTES, check_image_size, compressed_size
from vtr_cli.store.regular import read_regular

# base_link (x forward, y left, z up) from camera optical (z forward, x right, y down)
R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# a dataset's text file (times.txt, poses.txt, timestamps.txt) larger than this is not one:
# 64 MiB is 300,000 lines of poses.txt (~200 bytes a line), 8 hours at KITTI's 10 Hz
MAX_TEXT_BYTES = 64 * 2**20
MAX_CALIB_BYTES = 1 << 20  # a calibration text (or one oxts record) far larger is not one


@dataclass(frozen=True)
class ConvertConfig:
    """What to convert: ``kind`` is ``kitti`` or ``euroc``."""

    kind: str
    source: Path
    out: Path
    compressed: str | None = None
    force: bool = False
    first: int = 0  # keep frames first, first + every, ... (e.g. even and odd ones for a
    every: int = 1  # teach log and a repeat log of one recording)
    calib: Path | None = None  # KITTI: calib.txt (odometry) or calib_cam_to_cam.txt (raw)
    progress: Callable[[int, int], None] | None = None  # (pairs written, pairs to write)


@dataclass(frozen=True)
class ConvertResult:
    log: str
    pairs: int
    ground_truth_poses: int
    baseline_m: float
    wall_time_s: float

    def to_dict(self) -> dict:
        return asdict(self)


def _progressing(cfg: ConvertConfig, frames: range) -> Iterator[int]:
    """``frames``, each reported to ``cfg.progress`` once it has been written."""
    for done, i in enumerate(frames, 1):
        yield i
        if cfg.progress:
            cfg.progress(done, len(frames))


def _kept(cfg: ConvertConfig, n: int) -> range:
    """The frame indices a conversion keeps (``--first``, ``--every``)."""
    if cfg.every < 1 or cfg.first < 0 or cfg.first >= n:
        raise LogError(f"{cfg.source}: --first {cfg.first} --every {cfg.every} keeps no frame "
                       f"of {n}; use --every >= 1 and --first < {n}")
    return range(cfg.first, n, cfg.every)


def _images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in (".png", ".jpg", ".pgm"))


def _pgm_size(data: bytes, where: str) -> tuple[int, int, int]:
    """(width, height, bytes a pixel) from a binary PGM (P5) header."""
    m = re.match(rb"P5\s+(\d{1,9})\s+(\d{1,9})\s+(\d{1,5})\s", data)
    if m is None:
        raise LogError(f"{where}: not a PNG, JPEG or binary PGM image (corrupt)")
    return int(m[1]), int(m[2]), 2 if int(m[3]) > 255 else 1


def _read_file(path: Path, root: Path | None, limit: int, what: str) -> bytes:
    """The bytes of a dataset file, read by :func:`vtr_cli.store.regular.read_regular`: a
    regular file (never a FIFO or device, which would block or never end; never a link out of
    ``root``, the dataset folder) of at most ``limit`` bytes, checked before it is read.
    ``what`` names the kind of file in the messages."""
    return read_regular(path, what, limit, LogError, root, "no such file in the dataset",
                        "dataset folder")


def read_text(path: Path, root: Path | None, what: str, limit: int = MAX_TEXT_BYTES) -> str:
    """A dataset's text file (timestamps, poses, calibration) as :func:`_read_file` checks it,
    decoded as UTF-8."""
    try:
        return _read_file(path, root, limit, what).decode()
    except UnicodeDecodeError:
        raise LogError(f"{path}: not UTF-8 text; a {what} is a text file") from None


def _read_gray(path: Path, root: Path | None = None, shape: tuple[int, int] | None = None
               ) -> np.ndarray:
    """A dataset image as 8-bit grayscale, read by :func:`_read_file`, whose header size is
    within vtr's image limits, checked before anything is decoded; with ``shape`` (height,
    width) it must be that size (the first frame's: one camera, one size)."""
    data = _read_file(path, root, MAX_IMAGE_BYTES, "image (PNG, JPEG or PGM)")
    size = (_pgm_size(data, str(path)) if data.startswith(b"P5")
            else compressed_size(data, str(path)))
    width, height, pixel_bytes = size
    check_image_size(width, height, str(path), pixel_bytes)
    if shape is not None and (height, width) != shape:
        raise LogError(f"{path}: {width}x{height} px, not the first frame's "
                       f"{shape[1]}x{shape[0]}; the images of a camera share one size")
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise LogError(f"{path}: cannot read image")
    return img


def _pose_fields(T: np.ndarray) -> tuple[tuple, tuple]:
    return tuple(T[:3, 3]), quat_from_matrix(T[:3, :3])


def _check_rotation(R: np.ndarray, where: str) -> None:
    """A proper rotation (orthonormal, det +1, to 1e-3: what 6-digit text files keep)."""
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-3) and np.linalg.det(R) > 0):
        raise LogError(f"{where}: the rotation is not a rotation matrix (orthonormal, det +1)")
