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
import os
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from vtr_cli.datasets.common import (
    MAX_CALIB_BYTES,
    R_BASE_OPTICAL,
    ConvertResult,
    _check_rotation,
    _kept,
    _pose_fields,
    _progressing,
    _read_gray,
    read_text,
)
from vtr_cli.errors import CalibrationError, LogError, quoted
from vtr_cli.geometry import T_from, invert, quat_from_matrix, rotation_from_rpy
from vtr_cli.logs.calib import check_baseline_value, check_projections
from vtr_cli.logs.writer import LogWriter, camera_info_fields
from vtr_cli.validation import MAX_STAMP_NS

EARTH_RADIUS_M = 6378137.0  # the devkit's (WGS84 equatorial)
OXTS_FIELDS = 30  # lat lon alt roll pitch yaw vn ve vf vl vu ax ay az af al au wx wy wz wf wl
#                   wu pos_accuracy vel_accuracy navstat numsats posmode velmode orimode


def is_kitti_raw(src: Path) -> bool:
    """Whether ``src`` is a KITTI raw drive folder (``image_00/data`` and ``image_01/data``)."""
    return (src / "image_00" / "data").is_dir() and (src / "image_01" / "data").is_dir()


def read_calib(f: Path, root: Path | None = None) -> dict[str, np.ndarray]:
    """A KITTI ``key: numbers`` calibration file (``calib_time`` and other text keys left out);
    read as :func:`vtr_cli.commands.convert.read_text` checks it (within ``root``, when given)."""
    try:
        text = read_text(f, root, "KITTI calibration", MAX_CALIB_BYTES)
    except LogError as exc:
        raise CalibrationError(str(exc)) from None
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


def is_rectified(src: Path, calib: dict, f: Path, width: int, height: int) -> bool:
    """Whether the drive's images are rectified (sync) or raw (extract): as the folder's name
    says (``..._sync``, ``..._extract``), checked against the image size the calibration gives
    each (``S_rect_00``, ``S_00``), or, for a folder renamed (or a link named otherwise), by
    that size alone: a raw drive taken as rectified would be tracked without undistortion.
    ``calib``: ``f`` (calib_cam_to_cam.txt) as :func:`read_calib` reads it."""
    sizes = {True: calib.get("S_rect_00"), False: calib.get("S_00")}
    said = {"_sync": True, "_extract": False}
    kind = next((v for k, v in said.items() if src.name.endswith(k)), None)
    fits = {k: v is not None and v.size == 2 and (v[0], v[1]) == (width, height)
            for k, v in sizes.items()}
    if kind is None:
        if fits[True] != fits[False]:
            return fits[True]
        raise LogError(f"{src}: neither ..._sync nor ..._extract, and its {width}x{height} "
                       f"images fit neither S_rect_00 nor S_00 of {f}; name the folder as "
                       "KITTI does (2011_09_26_drive_NNNN_sync or ..._extract)")
    if sizes[kind] is not None and not fits[kind]:
        key = "S_rect_00" if kind else "S_00"
        raise LogError(f"{src}: its images are {width}x{height} px, but {f}'s {key} is "
                       f"{'x'.join(f'{x:g}' for x in sizes[kind])}: a "
                       f"{'sync' if kind else 'extract'} drive's images are "
                       f"{'rectified' if kind else 'raw'} at that size (another drive's "
                       "calibration, or a folder named for the other kind?)")
    return kind


def camera_models(calib: dict, f: Path, width: int, height: int, rectified: bool
                  ) -> list[dict]:
    """CameraInfo fields of image_00 and image_01 from ``calib_cam_to_cam.txt`` (``f``, read
    into ``calib``): the rectified pinhole cameras (sync) or the raw ones with their
    rectification (extract)."""
    Ps = [_get(calib, f, f"P_rect_{cam}", 12).reshape(3, 4) for cam in ("00", "01")]
    # one rectification makes both: the same fx, fy, cy (KITTI writes cx equal too; a right
    # cx of its own is carried, as calib.StereoCalibration.cx_right_px)
    check_projections(*Ps, str(f), ("P_rect_00", "P_rect_01"))
    infos = []
    for cam, P in zip(("00", "01"), Ps, strict=True):
        if rectified:
            info = camera_info_fields(width, height, P[0, 0], P[1, 1], P[0, 2], P[1, 2], P[0, 3])
        else:
            K = _get(calib, f, f"K_{cam}", 9).reshape(3, 3)
            R = _get(calib, f, f"R_rect_{cam}", 9).reshape(3, 3)
            if not (K[0, 0] > 0 and K[1, 1] > 0):
                raise CalibrationError(f"{f}: K_{cam} has focal lengths {K[0, 0]:g}, "
                                       f"{K[1, 1]:g} px; a camera's are positive")
            _check_rotation(R, f"{f}: R_rect_{cam}")
            info = camera_info_fields(width, height, 0, 0, 0, 0)
            info |= {"k": K.ravel().tolist(), "d": _get(calib, f, f"D_{cam}", 5).tolist(),
                     "r": R.ravel().tolist(), "p": P.ravel().tolist()}
        infos.append(info)
    check_baseline_value((Ps[0][0, 3] - Ps[1][0, 3]) / Ps[0][0, 0], str(f))
    return infos


def read_timestamps(f: Path, count: int, root: Path | None, what: str = "images") -> list[int]:
    """``timestamps.txt`` (``YYYY-MM-DD HH:MM:SS.fffffffff`` a line, local time as the devkit
    writes it, taken as UTC) as ns since the epoch; one per image (or oxts record, ``what``)."""
    text = read_text(f, root, "KITTI timestamps.txt")
    lines = [x.strip() for x in text.splitlines() if x.strip()]
    if len(lines) != count:
        raise LogError(f"{f}: {len(lines)} stamps for {count} {what}; they must agree")
    stamps = []
    for k, line in enumerate(lines):
        day, _, frac = line.partition(".")
        try:
            if frac and not (frac.isdigit() and frac.isascii() and len(frac) <= 9):
                raise ValueError(frac)
            t = datetime.strptime(day, "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc)
            ns = int(t.timestamp()) * 1_000_000_000 + int(frac.ljust(9, "0") if frac else 0)
        except ValueError:
            raise LogError(f"{f}: line {k + 1} {quoted(line)} is not YYYY-MM-DD "
                           "HH:MM:SS.fffffffff") from None
        if not 0 <= ns <= MAX_STAMP_NS:
            raise LogError(f"{f}: line {k + 1} {quoted(line)} is outside the times a ROS 2 "
                           "log holds (1970 to 2038)")
        if stamps and ns <= stamps[-1]:
            raise LogError(f"{f}: line {k + 1}: stamps must increase")
        stamps.append(ns)
    return stamps


def oxts_poses(files: list[Path], root: Path | None = None) -> list[np.ndarray]:
    """The IMU's poses (4x4, x forward, y left, z up) by the devkit's ``convertOxtsToPose``:
    Mercator x/y scaled by cos(first latitude), altitude, R = Rz(yaw) Ry(pitch) Rx(roll);
    relative to the first. ``root``: the drive folder the records must lie in."""
    poses, scale = [], None
    for f in files:
        text = read_text(f, root, "KITTI oxts record", MAX_CALIB_BYTES)
        try:
            v = np.array([float(x) for x in text.split()])
        except ValueError:
            raise LogError(f"{f}: not a KITTI oxts record ({OXTS_FIELDS} numbers)") from None
        if v.size != OXTS_FIELDS or not np.all(np.isfinite(v[:6])):
            raise LogError(f"{f}: {v.size} numbers; a KITTI oxts record has {OXTS_FIELDS}")
        lat, lon, alt, roll, pitch, yaw = v[:6]
        if not (abs(lat) < 90.0 and abs(lon) <= 180.0):  # the Mercator projection's domain
            raise LogError(f"{f}: latitude {lat:g} deg, longitude {lon:g} deg; a GPS fix has "
                           "a latitude within (-90, 90) and a longitude within [-180, 180]")
        if scale is None:
            scale = math.cos(math.radians(lat))
        t = [scale * math.radians(lon) * EARTH_RADIUS_M,
             scale * EARTH_RADIUS_M * math.log(math.tan(math.radians(90.0 + lat) / 2.0)), alt]
        poses.append(T_from(rotation_from_rpy(roll, pitch, yaw), t))
    first = invert(poses[0])
    return [first @ T for T in poses]


def _rigid(calib: dict, f: Path) -> np.ndarray:
    T = T_from(_get(calib, f, "R", 9).reshape(3, 3), _get(calib, f, "T", 3))
    _check_rotation(T[:3, :3], f"{f}: R")
    return T


def T_imu_cam(date_dir: Path, cam_to_cam: Path, calib: dict) -> np.ndarray:
    """The rectified left camera (00) in the IMU frame, from the date folder's calibration:
    imu -> velo -> cam0 (unrectified) -> R_rect_00 (of ``cam_to_cam``, read into ``calib``)."""
    imu_velo = date_dir / "calib_imu_to_velo.txt"
    velo_cam = date_dir / "calib_velo_to_cam.txt"
    for f in (imu_velo, velo_cam):
        if not os.path.lexists(f):
            raise CalibrationError(f"{f}: missing; the ground truth from oxts/ needs it (it "
                                   "comes with the drive's calibration)")
    T_velo_imu = _rigid(read_calib(imu_velo, date_dir), imu_velo)  # x_velo = T x_imu
    T_cam_velo = _rigid(read_calib(velo_cam, date_dir), velo_cam)
    R_rect = np.eye(4)
    R_rect[:3, :3] = _get(calib, cam_to_cam, "R_rect_00", 9).reshape(3, 3)
    # a rectification is a rotation: all zero was a LinAlgError, 2I doubled the ground truth
    _check_rotation(R_rect[:3, :3], f"{cam_to_cam}: R_rect_00")
    return np.linalg.inv(R_rect @ T_cam_velo @ T_velo_imu)


def drive(src: Path, calib: Path | None) -> dict:
    """Everything a conversion needs from a raw drive folder, checked before any writing:
    image lists, stamps, camera infos, ground truth (T_world_cam0 of each image, optical
    frame, relative to the first image; empty without oxts/)."""
    lefts = sorted((src / "image_00" / "data").glob("*.png"))
    rights = sorted((src / "image_01" / "data").glob("*.png"))
    if not lefts or [p.name for p in lefts] != [p.name for p in rights]:
        raise LogError(f"{src}: image_00/data and image_01/data must hold the same PNG frames")
    cam_to_cam = calib or src.parent / "calib_cam_to_cam.txt"
    if not os.path.lexists(cam_to_cam):
        raise CalibrationError(f"{cam_to_cam}: missing; pass --calib calib_cam_to_cam.txt "
                               "(from the drive's date folder)")
    # the date folder's own (not a link out of it), or the one given
    cc = read_calib(cam_to_cam, src.parent if calib is None else None)
    h, w = _read_gray(lefts[0], src).shape
    rectified = is_rectified(src, cc, cam_to_cam, w, h)
    infos = camera_models(cc, cam_to_cam, w, h, rectified)
    stamps = read_timestamps(src / "image_00" / "timestamps.txt", len(lefts), src)
    truth: list[np.ndarray] = []
    oxts = src / "oxts" / "data"
    if oxts.is_dir():
        records = sorted(oxts.glob("*.txt"))
        if not records:
            raise LogError(f"{oxts}: no oxts records (*.txt); remove oxts/ to convert the drive "
                           "without ground truth")
        if len(records) != len(lefts):
            records = [records[i] for i in _nearest_records(src, len(records), stamps)]
        T_ic = T_imu_cam(cam_to_cam.parent, cam_to_cam, cc)
        imu = oxts_poses(records, src)
        T0 = np.linalg.inv(imu[0] @ T_ic)
        truth = [T0 @ T @ T_ic for T in imu]
    return {"lefts": lefts, "rights": rights, "stamps": stamps, "infos": infos,
            "rectified": rectified, "truth": truth, "calib": cam_to_cam}


def _nearest_records(src: Path, count: int, stamps: list[int]) -> np.ndarray:
    """Extract drives log oxts at 100 Hz: the index of the record nearest each image stamp,
    which must lie within half an image period of it (else it is another frame's: the oxts
    stopped before the images, or started after them)."""
    f = src / "oxts" / "timestamps.txt"
    ostamps = np.array(read_timestamps(f, count, src, "oxts records"))
    s = np.array(stamps)
    hi = np.clip(np.searchsorted(ostamps, s), 0, count - 1)
    lo = np.clip(hi - 1, 0, count - 1)
    idx = np.where(np.abs(ostamps[lo] - s) <= np.abs(ostamps[hi] - s), lo, hi)
    tol = 0.5 * float(np.median(np.diff(s))) if s.size > 1 else 0.05e9
    far = np.flatnonzero(np.abs(ostamps[idx] - s) > tol)
    if far.size:
        raise LogError(f"{f}: no record within {tol / 1e6:.0f} ms of image {far[0]} (of "
                       f"{s.size}); the oxts records must cover the images (use --first and "
                       "the images the GPS/IMU saw, or remove oxts/)")
    return idx


def convert_kitti_raw(cfg):
    """Write the log of a raw drive (``cfg``: a ConvertConfig) as ``vtr convert kitti`` writes
    KITTI odometry folders; a ConvertResult."""
    t0 = time.perf_counter()
    d = drive(Path(cfg.source), cfg.calib)
    baseline = (d["infos"][0]["p"][3] - d["infos"][1]["p"][3]) / d["infos"][0]["p"][0]
    kind = "image_rect" if d["rectified"] else "image_raw"
    C = np.eye(4)
    C[:3, :3] = R_BASE_OPTICAL
    q_opt = quat_from_matrix(R_BASE_OPTICAL)
    frames = _kept(cfg, len(d["lefts"]))
    shape = (d["infos"][0]["height"], d["infos"][0]["width"])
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
                          _read_gray(path, Path(cfg.source), shape), cfg.compressed)
            if d["truth"]:
                out.pose("/ground_truth/pose", t, "world", *_pose_fields(C @ d["truth"][i] @ C.T))
        path = out.close()
    return ConvertResult(str(path), len(frames), len(frames) if d["truth"] else 0, baseline,
                         time.perf_counter() - t0)
