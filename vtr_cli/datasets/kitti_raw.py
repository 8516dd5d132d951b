"""KITTI raw drives (``vtr convert kitti``): the layout most users download.

A drive folder ``2011_09_26_drive_NNNN_sync/`` (rectified) or ``..._extract/`` (unrectified)
holds ``image_00/`` (left gray) and ``image_01/`` (right gray), each with ``data/*.png`` and
``timestamps.txt``, and optionally ``oxts/`` (GPS/IMU: ``data/*.txt``, ``timestamps.txt``).
The calibration ``calib_cam_to_cam.txt`` lies in the date folder above (or is given with
``--calib``); ``calib_imu_to_velo.txt`` and ``calib_velo_to_cam.txt`` beside it place the IMU.

The log has the images on ``/stereo/{left,right}/image_rect`` (sync: CameraInfo from
``P_rect_00`` / ``P_rect_01``) or ``/stereo/{left,right}/image_raw`` (extract: CameraInfo with
K, D, R_rect and P_rect, so that vtr rectifies), real stamps from ``timestamps.txt``, and, with
``oxts/``, ground truth on ``/ground_truth/pose``: the devkit's conversion (Mercator
projection scaled at the first fix's latitude, roll-pitch-yaw from the IMU) of the IMU pose,
carried to the left camera through the calibration, as ``base_link`` at the left camera
(REP 103 axes) relative to the first frame, like KITTI odometry's ``poses.txt``.
"""

from __future__ import annotations

import math
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from vtr_cli.errors import CalibrationError, LogError
from vtr_cli.logs.calib import check_baseline_value

EARTH_RADIUS_M = 6378137.0  # the devkit's (WGS84 equatorial)
OXTS_FIELDS = 30  # lat lon alt roll pitch yaw vn ve vf vl vu ax ay az af al au wx wy wz wf wl
#                   wu pos_accuracy vel_accuracy navstat numsats posmode velmode orimode
MAX_CALIB_BYTES = 1 << 20  # a calibration text far larger than this is not one


def is_kitti_raw(src: Path) -> bool:
    """Whether ``src`` is a KITTI raw drive folder (``image_00/data`` and ``image_01/data``)."""
    return (src / "image_00" / "data").is_dir() and (src / "image_01" / "data").is_dir()


def read_calib(f: Path) -> dict[str, np.ndarray]:
    """A KITTI ``key: numbers`` calibration file (``calib_time`` and other text keys left out)."""
    try:
        if f.stat().st_size > MAX_CALIB_BYTES:
            raise CalibrationError(f"{f}: {f.stat().st_size} bytes; a KITTI calibration file "
                                   f"is under {MAX_CALIB_BYTES} bytes")
        text = f.read_text(errors="replace")
    except OSError as exc:
        raise CalibrationError(f"{f}: cannot read ({exc.strerror}); give the drive's date "
                               "folder calibration with --calib") from None
    out = {}
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if not sep:
            continue
        try:
            out[key.strip()] = np.array([float(x) for x in value.split()])
        except ValueError:
            continue  # calib_time and the like
    return out


def _get(calib: dict, f: Path, key: str, size: int) -> np.ndarray:
    v = calib.get(key)
    if v is None or v.size != size or not np.all(np.isfinite(v)):
        raise CalibrationError(f"{f}: {key} must be {size} finite numbers"
                               + ("" if v is None else f", not {v.size}"))
    return v


def camera_models(f: Path, width: int, height: int, rectified: bool) -> list[dict]:
    """CameraInfo fields of image_00 and image_01 from ``calib_cam_to_cam.txt``: the rectified
    pinhole cameras (sync) or the raw ones with their rectification (extract)."""
    from vtr_cli.logs.writer import camera_info_fields

    calib = read_calib(f)
    infos = []
    for cam in ("00", "01"):
        P = _get(calib, f, f"P_rect_{cam}", 12).reshape(3, 4)
        if rectified:
            info = camera_info_fields(width, height, P[0, 0], P[1, 1], P[0, 2], P[1, 2], P[0, 3])
        else:
            info = camera_info_fields(width, height, 0, 0, 0, 0)
            info |= {"k": _get(calib, f, f"K_{cam}", 9).tolist(),
                     "d": _get(calib, f, f"D_{cam}", 5).tolist(),
                     "r": _get(calib, f, f"R_rect_{cam}", 9).tolist(), "p": P.ravel().tolist()}
        infos.append(info)
    p_left, p_right = infos[0]["p"], infos[1]["p"]
    if p_left[0] <= 0:
        raise CalibrationError(f"{f}: P_rect_00 has focal length {p_left[0]:g}")
    check_baseline_value((p_left[3] - p_right[3]) / p_left[0], str(f))
    return infos


def read_timestamps(f: Path, count: int) -> list[int]:
    """``timestamps.txt`` (``YYYY-MM-DD HH:MM:SS.fffffffff`` a line, local time as the devkit
    writes it, taken as UTC) as ns since the epoch; one per image."""
    try:
        lines = [x.strip() for x in f.read_text().splitlines() if x.strip()]
    except OSError as exc:
        raise LogError(f"{f}: cannot read ({exc.strerror}); a KITTI raw camera folder has "
                       "one") from None
    if len(lines) != count:
        raise LogError(f"{f}: {len(lines)} stamps for {count} images; they must agree")
    stamps = []
    for k, line in enumerate(lines):
        day, _, frac = line.partition(".")
        try:
            t = datetime.strptime(day, "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc)
            ns = int(frac.ljust(9, "0")[:9]) if frac else 0
        except ValueError:
            raise LogError(f"{f}: line {k + 1} {line!r} is not YYYY-MM-DD HH:MM:SS.fff") from None
        stamps.append(int(t.timestamp()) * 1_000_000_000 + ns)
    if np.any(np.diff(stamps) <= 0):
        raise LogError(f"{f}: stamps must increase")
    return stamps


def oxts_poses(files: list[Path]) -> list[np.ndarray]:
    """The IMU's poses (4x4, x forward, y left, z up) by the devkit's ``convertOxtsToPose``:
    Mercator x/y scaled by cos(first latitude), altitude, R = Rz(yaw) Ry(pitch) Rx(roll);
    relative to the first."""
    poses, scale = [], None
    for f in files:
        try:
            v = np.array([float(x) for x in f.read_text().split()])
        except (OSError, ValueError):
            raise LogError(f"{f}: not a KITTI oxts record ({OXTS_FIELDS} numbers)") from None
        if v.size != OXTS_FIELDS or not np.all(np.isfinite(v[:6])):
            raise LogError(f"{f}: {v.size} numbers; a KITTI oxts record has {OXTS_FIELDS}")
        lat, lon, alt, roll, pitch, yaw = v[:6]
        if scale is None:
            scale = math.cos(math.radians(lat))
        t = [scale * math.radians(lon) * EARTH_RADIUS_M,
             scale * EARTH_RADIUS_M * math.log(math.tan(math.radians(90.0 + lat) / 2.0)), alt]
        cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                                  math.sin(pitch), math.cos(yaw), math.sin(yaw))
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rz @ Ry @ Rx, t
        poses.append(T)
    first = np.linalg.inv(poses[0])
    return [first @ T for T in poses]


def _rigid(calib: dict, f: Path) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _get(calib, f, "R", 9).reshape(3, 3)
    T[:3, 3] = _get(calib, f, "T", 3)
    return T


def T_imu_cam(date_dir: Path, cam_to_cam: Path) -> np.ndarray:
    """The rectified left camera (00) in the IMU frame, from the date folder's calibration:
    imu -> velo -> cam0 (unrectified) -> R_rect_00."""
    imu_velo = date_dir / "calib_imu_to_velo.txt"
    velo_cam = date_dir / "calib_velo_to_cam.txt"
    for f in (imu_velo, velo_cam):
        if not f.is_file():
            raise CalibrationError(f"{f}: missing; the ground truth from oxts/ needs it (it "
                                   "comes with the drive's calibration)")
    T_velo_imu = _rigid(read_calib(imu_velo), imu_velo)  # x_velo = T x_imu
    T_cam_velo = _rigid(read_calib(velo_cam), velo_cam)
    R_rect = np.eye(4)
    R_rect[:3, :3] = _get(read_calib(cam_to_cam), cam_to_cam, "R_rect_00", 9).reshape(3, 3)
    return np.linalg.inv(R_rect @ T_cam_velo @ T_velo_imu)


def drive(src: Path, calib: Path | None) -> dict:
    """Everything a conversion needs from a raw drive folder, checked before any writing:
    image lists, stamps, camera infos, ground truth (T_world_cam0 of each image, optical
    frame, relative to the first image; empty without oxts/)."""
    from vtr_cli.convert import _read_gray

    lefts = sorted((src / "image_00" / "data").glob("*.png"))
    rights = sorted((src / "image_01" / "data").glob("*.png"))
    if not lefts or [p.name for p in lefts] != [p.name for p in rights]:
        raise LogError(f"{src}: image_00/data and image_01/data must hold the same PNG frames")
    cam_to_cam = calib or src.parent / "calib_cam_to_cam.txt"
    if not cam_to_cam.is_file():
        raise CalibrationError(f"{cam_to_cam}: missing; pass --calib calib_cam_to_cam.txt "
                               "(from the drive's date folder)")
    h, w = _read_gray(lefts[0], src).shape
    rectified = not src.name.endswith("_extract")
    infos = camera_models(cam_to_cam, w, h, rectified)
    stamps = read_timestamps(src / "image_00" / "timestamps.txt", len(lefts))
    truth: list[np.ndarray] = []
    oxts = src / "oxts" / "data"
    if oxts.is_dir():
        records = sorted(oxts.glob("*.txt"))
        if len(records) != len(lefts):
            # extract drives log oxts at 100 Hz: the record nearest each image stamp
            ostamps = np.array(read_timestamps(src / "oxts" / "timestamps.txt", len(records)))
            idx = np.clip(np.searchsorted(ostamps, stamps), 1, len(records) - 1)
            idx -= (np.array(stamps) - ostamps[idx - 1]) < (ostamps[idx] - np.array(stamps))
            records = [records[i] for i in idx]
        T_ic = T_imu_cam(cam_to_cam.parent, cam_to_cam)
        imu = oxts_poses(records)
        T0 = np.linalg.inv(imu[0] @ T_ic)
        truth = [T0 @ T @ T_ic for T in imu]
    return {"lefts": lefts, "rights": rights, "stamps": stamps, "infos": infos,
            "rectified": rectified, "truth": truth, "calib": cam_to_cam}


def convert_kitti_raw(cfg):
    """Write the log of a raw drive (``cfg``: a ConvertConfig) as ``vtr_cli.convert`` writes
    KITTI odometry folders; a ConvertResult."""
    from vtr_cli.convert import (
        R_BASE_OPTICAL,
        ConvertResult,
        _kept,
        _pose_fields,
        _progressing,
        _read_gray,
    )
    from vtr_cli.geometry import quat_from_matrix
    from vtr_cli.logs.writer import LogWriter

    t0 = time.perf_counter()
    d = drive(Path(cfg.source), cfg.calib)
    baseline = (d["infos"][0]["p"][3] - d["infos"][1]["p"][3]) / d["infos"][0]["p"][0]
    kind = "image_rect" if d["rectified"] else "image_raw"
    C = np.eye(4)
    C[:3, :3] = R_BASE_OPTICAL
    q_opt = quat_from_matrix(R_BASE_OPTICAL)
    frames = _kept(cfg, len(d["lefts"]))
    with LogWriter(cfg.out, force=cfg.force) as out:
        out.tf_static(d["stamps"][0], [
            ("base_link", "stereo_left_optical", (0.0, 0.0, 0.0), q_opt),
            ("base_link", "stereo_right_optical", (0.0, -baseline, 0.0), q_opt)])
        for i in _progressing(cfg, frames):
            t = d["stamps"][i]
            for side, path, info in (("left", d["lefts"][i], d["infos"][0]),
                                     ("right", d["rights"][i], d["infos"][1])):
                frame = f"stereo_{side}_optical"
                out.camera_info(f"/stereo/{side}/camera_info", t, frame, info)
                out.image(f"/stereo/{side}/{kind}", t, frame,
                          _read_gray(path, Path(cfg.source)), cfg.compressed)
            if d["truth"]:
                out.pose("/ground_truth/pose", t, "world", *_pose_fields(C @ d["truth"][i] @ C.T))
        path = out.close()
    return ConvertResult(str(path), len(frames), len(frames) if d["truth"] else 0, baseline,
                         time.perf_counter() - t0)
