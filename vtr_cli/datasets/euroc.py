"""EuRoC sequences (``cam0/``, ``cam1/`` with ``data.csv`` and ``sensor.yaml``, optionally below
``mav0/``) as a log: raw images on ``/cam0/image_raw`` and ``/cam1/image_raw`` with CameraInfo
holding K, D and the stereo rectification R, P, so readers rectify them; ``/tf_static`` from
``T_BS``; ground truth of the body frame on ``/ground_truth/pose``.
"""

from __future__ import annotations

import csv
import io
import os
import time
from pathlib import Path, PurePosixPath

import numpy as np
import pandas as pd

from vtr_cli.datasets.common import (
    MAX_CALIB_BYTES,
    MAX_TEXT_BYTES,
    ConvertConfig,
    ConvertResult,
    _check_rotation,
    _kept,
    _pose_fields,
    _progressing,
    _read_file,
    _read_gray,
    read_text,
)
from vtr_cli.errors import LogError
from vtr_cli.logs.calib import euroc_camera
from vtr_cli.logs.stereo import read_calibration
from vtr_cli.logs.writer import LogWriter, camera_info_fields
from vtr_cli.store.regular import inside
from vtr_cli.validation import MAX_STAMP_NS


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
