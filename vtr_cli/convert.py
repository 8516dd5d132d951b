"""``vtr convert kitti|euroc``: dataset folders to ROS 2 MCAP stereo logs.

- KITTI odometry (``image_l/`` + ``image_r/`` or ``image_0/`` + ``image_1/``, ``calib.txt``,
  optional ``times.txt`` and ``poses.txt``): rectified images on ``/stereo/{left,right}/image_rect``
  with CameraInfo from the projection matrices, ground truth on ``/ground_truth/pose``.
- KITTI raw drives (``..._sync/`` or ``..._extract/`` with ``image_00/``, ``image_01/``):
  ``vtr_cli.datasets.kitti_raw``.
- EuRoC (``cam0/``, ``cam1/`` with ``data.csv`` and ``sensor.yaml``, optionally below ``mav0/``):
  raw images on ``/cam0/image_raw`` and ``/cam1/image_raw`` with CameraInfo holding K, D and the
  stereo rectification R, P, so readers rectify them; ``/tf_static`` from ``T_BS``.

Ground-truth poses are of ``base_link`` in ``world`` (REP 103 axes). For KITTI ``base_link`` is at
the left camera with x along its optical axis; for EuRoC it is the body frame.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path, PurePosixPath

import cv2
import numpy as np
import pandas as pd

from vtr_cli.errors import LogError
from vtr_cli.geometry import quat_from_matrix
from vtr_cli.logs.calib import euroc_camera
from vtr_cli.logs.images import MAX_IMAGE_BYTES, check_image_size, compressed_size
from vtr_cli.logs.stereo import read_calibration
from vtr_cli.logs.writer import LogWriter, camera_info_fields
from vtr_cli.store.regular import inside, read_regular
from vtr_cli.validation import MAX_STAMP_NS

# base_link (x forward, y left, z up) from camera optical (z forward, x right, y down)
R_BASE_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
KITTI_RATE_HZ = 10.0
STAMP_ORIGIN_NS = 1_000_000_000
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


def _kitti_times(f: Path, n: int) -> list[int]:
    """Stamps (ns) of KITTI ``times.txt`` (seconds since the start, one per frame)."""
    text = read_text(f, f.parent, "KITTI times.txt")
    try:
        times = [float(x) for x in text.split()]
    except ValueError:
        raise LogError(f"{f}: not a KITTI times.txt (one time in seconds per line)") from None
    if len(times) < n:
        raise LogError(f"{f}: {len(times)} times for {n} frames; give one time per image")
    for i, t in enumerate(times[:n]):
        if not (math.isfinite(t) and 0.0 <= t and STAMP_ORIGIN_NS + t * 1e9 <= MAX_STAMP_NS):
            raise LogError(f"{f}: line {i + 1}: time {t!r} s is not a time from the start of "
                           f"the recording (finite, 0 to {MAX_STAMP_NS / 1e9:.0f} s)")
        if i and t < times[i - 1]:
            raise LogError(f"{f}: line {i + 1}: time {t:g} s goes back in time")
    return [STAMP_ORIGIN_NS + round(t * 1e9) for t in times[:n]]


def _kitti_poses(f: Path) -> list[np.ndarray]:
    """KITTI ``poses.txt``: 3x4 poses of the left camera in the first one's frame."""
    text = read_text(f, f.parent, "KITTI poses.txt")
    try:
        rows = np.loadtxt(io.StringIO(text), ndmin=2)
    except ValueError:
        raise LogError(f"{f}: not a KITTI poses.txt (12 numbers per line)") from None
    if rows.shape[1] != 12 or not np.all(np.isfinite(rows)):
        raise LogError(f"{f}: {rows.shape[1]} columns, or values not finite; a KITTI poses.txt "
                       "holds 12 finite numbers per line (a 3x4 pose)")
    poses = []
    C = np.eye(4)
    C[:3, :3] = R_BASE_OPTICAL
    for i, r in enumerate(rows):
        T_cam0_cam = np.vstack([r.reshape(3, 4), [0, 0, 0, 1]])
        _check_rotation(T_cam0_cam[:3, :3], f"{f}: line {i + 1}")
        poses.append(C @ T_cam0_cam @ np.linalg.inv(C))
    return poses


def _check_rotation(R: np.ndarray, where: str) -> None:
    """A proper rotation (orthonormal, det +1, to 1e-3: what 6-digit text files keep)."""
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-3) and np.linalg.det(R) > 0):
        raise LogError(f"{where}: the rotation is not a rotation matrix (orthonormal, det +1)")


def convert_kitti(cfg: ConvertConfig) -> ConvertResult:
    from vtr_cli.datasets.kitti_raw import convert_kitti_raw, is_kitti_raw

    t0 = time.perf_counter()
    src = Path(cfg.source)
    if is_kitti_raw(src):
        return convert_kitti_raw(cfg)
    pairs = [(src / a, src / b) for a, b in (("image_l", "image_r"), ("image_0", "image_1"))
             if (src / a).is_dir() and (src / b).is_dir()]
    if not pairs:
        raise LogError(f"{src}: no KITTI stereo folders (image_l/image_r or image_0/image_1)")
    left_dir, right_dir = pairs[0]
    lefts, rights = _images(left_dir), _images(right_dir)
    if [p.name for p in lefts] != [p.name for p in rights] or not lefts:
        raise LogError(f"{src}: {left_dir.name}/ and {right_dir.name}/ hold different frames")
    h, w = _read_gray(lefts[0], src).shape
    # --calib: the user's calibration file in place of the folder's calib.txt (the same format)
    calib = Path(cfg.calib) if cfg.calib is not None else src / "calib.txt"
    if os.path.lexists(calib):  # a FIFO or a link out refused before it is read
        read_text(calib, None if cfg.calib is not None else src, "KITTI calib.txt",
                  MAX_CALIB_BYTES)
    cal = read_calibration([calib], w, h)
    times_file = src / "times.txt"
    if os.path.lexists(times_file):
        stamps = _kitti_times(times_file, len(lefts))
    else:
        stamps = [STAMP_ORIGIN_NS + round(i * 1e9 / KITTI_RATE_HZ) for i in range(len(lefts))]
    poses = _kitti_poses(src / "poses.txt") if os.path.lexists(src / "poses.txt") else []
    info_l = camera_info_fields(w, h, cal.fx_px, cal.fy_px, cal.cx_px, cal.cy_px)
    info_r = camera_info_fields(w, h, cal.fx_px, cal.fy_px, cal.cx_right_px, cal.cy_px,
                                -cal.fx_px * cal.baseline_m)
    q_opt = quat_from_matrix(R_BASE_OPTICAL)
    with LogWriter(cfg.out, force=cfg.force) as out:
        out.tf_static(stamps[0], [
            ("base_link", "stereo_left_optical", (0.0, 0.0, 0.0), q_opt),
            ("base_link", "stereo_right_optical", (0.0, -cal.baseline_m, 0.0), q_opt)])
        for i in _progressing(cfg, _kept(cfg, len(lefts))):
            lp, rp, t = lefts[i], rights[i], stamps[i]
            for side, path, info in (("left", lp, info_l), ("right", rp, info_r)):
                frame = f"stereo_{side}_optical"
                out.camera_info(f"/stereo/{side}/camera_info", t, frame, info)
                out.image(f"/stereo/{side}/image_rect", t, frame,
                          _read_gray(path, src, (h, w)), cfg.compressed)
            if i < len(poses):
                out.pose("/ground_truth/pose", t, "world", *_pose_fields(poses[i]))
        path = out.close()
    kept = _kept(cfg, len(lefts))
    return ConvertResult(str(path), len(kept), sum(i < len(poses) for i in kept), cal.baseline_m,
                         time.perf_counter() - t0)


def _euroc_list(cam_dir: Path, root: Path) -> dict[int, Path]:
    """EuRoC ``camN/data.csv`` (read within the dataset folder ``root``): image stamp (ns) ->
    image file, which must lie in ``data/``."""
    f = cam_dir / "data.csv"
    data = cam_dir / "data"
    text = read_text(f, root, "EuRoC data.csv")
    try:
        rows = [(i, r) for i, r in enumerate(csv.reader(io.StringIO(text, newline="")), 1)
                if r and not r[0].startswith("#")]
        out = {}
        for i, r in rows:
            t, name = int(r[0]), r[1].strip()
            if not 0 <= t <= MAX_STAMP_NS:
                raise LogError(f"{f}: row {i}: timestamp {t} ns is outside 0 to {MAX_STAMP_NS}")
            rel = PurePosixPath(name)
            if (not name or rel.is_absolute() or ".." in rel.parts
                    or not inside(data / rel, data)):
                raise LogError(f"{f}: row {i}: image {name!r} is not a file inside {data}; "
                               "vtr reads only the dataset's own images")
            out[t] = data / rel
        return out
    except (ValueError, IndexError, csv.Error):
        raise LogError(f"{f}: not an EuRoC data.csv (timestamp [ns], filename)") from None


def convert_euroc(cfg: ConvertConfig) -> ConvertResult:
    t0 = time.perf_counter()
    src = Path(cfg.source)
    root = src / "mav0" if (src / "mav0" / "cam0").is_dir() else src
    cams = [root / "cam0", root / "cam1"]
    if not all(c.is_dir() for c in cams):
        raise LogError(f"{src}: no EuRoC cam0/ and cam1/ folders")
    for c in cams:  # a FIFO or a link out refused before the calibration reader opens it
        read_text(c / "sensor.yaml", src, "EuRoC sensor.yaml", MAX_CALIB_BYTES)
    cal = read_calibration([c / "sensor.yaml" for c in cams])
    lists = [_euroc_list(c, src) for c in cams]
    stamps = sorted(set(lists[0]) & set(lists[1]))
    if not stamps:
        raise LogError(f"{src}: cam0 and cam1 share no timestamps")
    T_BS = [euroc_camera(c / "sensor.yaml")[1] for c in cams]
    for c, T in zip(cams, T_BS, strict=True):
        _check_rotation(T[:3, :3], f"{c / 'sensor.yaml'}: T_BS")
    infos = []
    for cam in (cal.left, cal.right):
        info = camera_info_fields(cal.width, cal.height, 0, 0, 0, 0)
        info |= {"d": [float(v) for v in cam.D] + [0.0] * (5 - cam.D.size),
                 "k": [float(v) for v in cam.K.ravel()], "r": [float(v) for v in cam.R.ravel()],
                 "p": [float(v) for v in cam.P.ravel()]}
        infos.append(info)
    truth = _euroc_ground_truth(root / "state_groundtruth_estimate0" / "data.csv", src)
    with LogWriter(cfg.out, force=cfg.force) as out:
        out.tf_static(stamps[0], [("base_link", f"cam{i}", *_pose_fields(T)) for i, T in
                                  enumerate(T_BS)])
        for k in _progressing(cfg, _kept(cfg, len(stamps))):
            t = stamps[k]
            for i in (0, 1):
                out.camera_info(f"/cam{i}/camera_info", t, f"cam{i}", infos[i])
                out.image(f"/cam{i}/image_raw", t, f"cam{i}",
                          _read_gray(lists[i][t], src, (cal.height, cal.width)), cfg.compressed)
        for t, r in zip(truth[0], truth[1], strict=True):
            out.pose("/ground_truth/pose", int(t), "world", tuple(r[:3]), tuple(r[3:]))
        path = out.close()
    return ConvertResult(str(path), len(_kept(cfg, len(stamps))), len(truth[0]), cal.baseline_m,
                         time.perf_counter() - t0)


def _euroc_ground_truth(f: Path, root: Path) -> tuple[np.ndarray, np.ndarray]:
    """EuRoC ``state_groundtruth_estimate0/data.csv``, read within the dataset folder
    ``root`` and of at most :data:`MAX_TEXT_BYTES`: the stamps (ns, int64: a float64 would
    round them to 256 ns) and, per row, the position (m) and quaternion (x, y, z, w) of the
    body in the world; empty when the dataset has none."""
    if not os.path.lexists(f):
        return np.zeros(0, np.int64), np.zeros((0, 7))
    data = _read_file(f, root, MAX_TEXT_BYTES, "EuRoC ground truth")
    try:  # parsed in place from the bytes, the columns vtr uses only
        frame = pd.read_csv(io.BytesIO(data), comment="#", header=None, skip_blank_lines=True,
                            usecols=range(8), dtype={0: np.int64, **dict.fromkeys(
                                range(1, 8), np.float64)}, engine="c")
    except pd.errors.EmptyDataError:
        return np.zeros(0, np.int64), np.zeros((0, 7))
    except (ValueError, OverflowError, UnicodeDecodeError, pd.errors.ParserError):
        raise LogError(f"{f}: not an EuRoC ground-truth file: EuRoC ground truth holds "
                       "timestamp [ns], p_RS_R x y z [m], q_RS w x y z, ... per row") from None
    stamps = frame[0].to_numpy(np.int64)
    rows = frame[list(range(1, 8))].to_numpy(np.float64)
    q = rows[:, [4, 5, 6, 3]]  # w x y z -> x y z w
    bad = ~np.all(np.isfinite(rows), axis=1) | (stamps < 0) | (stamps > MAX_STAMP_NS) | (
        np.abs(np.linalg.norm(q, axis=1) - 1.0) > 1e-3)
    if bad.any():
        i = int(np.argmax(bad))
        raise LogError(f"{f}: data row {i + 1}: values not finite, timestamp out of range or "
                       "quaternion not of unit length")
    return stamps, np.hstack([rows[:, :3], q])


def convert(cfg: ConvertConfig) -> ConvertResult:
    """Convert a dataset folder to a log."""
    if not Path(cfg.source).is_dir():
        raise LogError(f"{cfg.source}: no such dataset folder")
    return {"kitti": convert_kitti, "euroc": convert_euroc}[cfg.kind](cfg)
