"""KITTI odometry sequences (``image_l/`` + ``image_r/`` or ``image_0/`` + ``image_1/``,
``calib.txt``, optional ``times.txt`` and ``poses.txt``) as a log: rectified images on
``/stereo/{left,right}/image_rect`` with CameraInfo from the projection matrices, ground truth on
``/ground_truth/pose`` (``base_link`` at the left camera, x along its optical axis). A raw drive
is handed to :mod:`vtr_cli.datasets.kitti_raw`.
"""

from __future__ import annotations

import io
import math
import os
import time
from pathlib import Path

import numpy as np

from vtr_cli.datasets.common import (
    MAX_CALIB_BYTES,
    R_BASE_OPTICAL,
    ConvertConfig,
    ConvertResult,
    _check_rotation,
    _images,
    _kept,
    _pose_fields,
    _progressing,
    _read_gray,
    read_text,
)
from vtr_cli.datasets.kitti_raw import convert_kitti_raw, is_kitti_raw
from vtr_cli.errors import LogError
from vtr_cli.geometry import invert, quat_from_matrix
from vtr_cli.logs.stereo import read_calibration
from vtr_cli.logs.writer import LogWriter, camera_info_fields
from vtr_cli.validation import MAX_STAMP_NS

KITTI_RATE_HZ = 10.0
STAMP_ORIGIN_NS = 1_000_000_000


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
        poses.append(C @ T_cam0_cam @ invert(C))
    return poses


def convert_kitti(cfg: ConvertConfig) -> ConvertResult:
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
