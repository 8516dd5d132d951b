"""``vtr convert kitti`` on KITTI raw and odometry folders built the way the devkit lays them
out, and crafted: ground truth through the devkit's frames, and every crafted file (a FIFO, a
link out, a bomb, a frame of another size, non-numbers) refused naming the file."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.helpers.kitti import (
    ODOMETRY_FILES,
    N,
    mat,
    odometry,
    truth,
    write_drive,
)
from vtr_cli.commands.convert import ConvertConfig, convert
from vtr_cli.datasets.common import R_BASE_OPTICAL
from vtr_cli.errors import CalibrationError, LimitError, LogError, OutputExistsError

VTR = [sys.executable, "-m", "vtr_cli"]


def vtr_convert(src, out, timeout_s=60.0) -> subprocess.CompletedProcess:
    """``vtr convert kitti SRC --out OUT``; a hang (a FIFO read) fails the test at timeout_s."""
    return subprocess.run([*VTR, "convert", "kitti", str(src), "--out", str(out)],
                          capture_output=True, text=True, timeout=timeout_s)


def one_line(p: subprocess.CompletedProcess, *fragments: str) -> None:
    """Exit 1 with one ``vtr: error:`` line naming ``fragments``, no traceback."""
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("vtr: error: ")]
    assert p.returncode == 1 and len(errors) == 1 and "Traceback" not in p.stderr, p.stderr
    assert all(f in errors[0] for f in fragments), errors[0]


def edit(f, old, new):
    text = f.read_text()
    assert old in text  # the edit is really made
    f.write_text(text.replace(old, new))


# --- ground truth from oxts, against the devkit's formulas written out here -----------------

def test_raw_ground_truth_follows_the_devkit_with_roll_pitch_and_lever_arms(tmp_path):
    """oxts records with roll, pitch and yaw all moving, through a non-identity IMU -> velo ->
    camera chain and R_rect_00: the log's /ground_truth/pose is the devkit's
    convertOxtsToPose (scale = cos(lat0), Mercator x/y, R = Rz(yaw) Ry(pitch) Rx(roll), here by
    scipy's intrinsic ZYX Euler angles) carried to the rectified left camera (T_cam_imu =
    R_rect_00 T_cam_velo T_velo_imu, as the devkit's readme gives it), in REP 103 axes."""
    d = write_drive(tmp_path, oxts=True)
    date = d.parent
    rng = np.random.default_rng(4)
    R_vi = Rotation.from_rotvec([0.01, -0.02, 0.03]).as_matrix()
    t_vi = np.array([-0.81, 0.32, -0.80])  # 2011_09_26's imu -> velo, roughly
    R_cv = Rotation.from_rotvec([-1.2, 1.2, -1.2]).as_matrix()
    t_cv = np.array([-0.004, -0.076, -0.27])
    R_rect = Rotation.from_rotvec([0.003, -0.004, 0.001]).as_matrix()
    (date / "calib_imu_to_velo.txt").write_text(f"calib_time: x\nR: {mat(R_vi)}\nT: {mat(t_vi)}\n")
    (date / "calib_velo_to_cam.txt").write_text(
        f"calib_time: x\nR: {mat(R_cv)}\nT: {mat(t_cv)}\ndelta_f: 0 0\ndelta_c: 0 0\n")
    edit(date / "calib_cam_to_cam.txt", f"R_rect_00: {mat(np.eye(3))}", f"R_rect_00: {mat(R_rect)}")
    recs = []
    for k in range(N):
        lat, lon = 49.011 + 1e-5 * k + 2e-6 * k * k, 8.423 + 1.3e-5 * k
        rpy = (0.02 * math.sin(k), -0.03 + 0.01 * k, 1.1 + 0.08 * k)
        recs.append([lat, lon, 115.0 + 0.2 * k, *rpy] + list(rng.normal(size=24)))
        (d / "oxts" / "data" / f"{k:010d}.txt").write_text(" ".join(f"{v:.12f}" for v in recs[-1]))
    res = convert(ConvertConfig("kitti", d, tmp_path / "k.mcap"))
    assert res.ground_truth_poses == N

    er = 6378137.0
    scale = np.cos(np.deg2rad(recs[0][0]))
    T_wi = []
    for lat, lon, alt, roll, pitch, yaw, *_ in recs:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        T[:3, 3] = (scale * np.deg2rad(lon) * er,
                    scale * er * np.log(np.tan(np.deg2rad(90 + lat) / 2)), alt)
        T_wi.append(T)

    def rigid(R, t):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        return T

    T_cam_imu = rigid(R_rect, 0) @ rigid(R_cv, t_cv) @ rigid(R_vi, t_vi)
    C = rigid(R_BASE_OPTICAL, 0)
    for k, T in enumerate(truth(tmp_path / "k.mcap")):
        T_c0_ck = np.linalg.inv(T_wi[0] @ np.linalg.inv(T_cam_imu)) @ T_wi[k] @ np.linalg.inv(
            T_cam_imu)
        expected = C @ T_c0_ck @ C.T
        # positions to 1 mm (float32-free doubles through a 7 m path; the records keep 1e-12 deg)
        np.testing.assert_allclose(T[:3, 3], expected[:3, 3], atol=1e-3)
        np.testing.assert_allclose(T[:3, :3], expected[:3, :3], atol=1e-6)


# --- crafted raw drives: one-line errors naming the file ------------------------------------

def stamps_file(d):
    return d / "image_00" / "timestamps.txt"


def oxts_record(d, k=0):
    return d / "oxts" / "data" / f"{k:010d}.txt"


def _link_out(f):
    f.unlink()
    f.symlink_to(f.parents[3] / "elsewhere.txt")
    (f.parents[3] / "elsewhere.txt").write_text(
        "".join(f"2011-09-26 13:02:25.{k}\n" for k in range(N)))


def _latitude(value):
    def craft(d):
        f = oxts_record(d, 1)
        f.write_text(" ".join([value] + f.read_text().split()[1:]))
    return craft


def _right_focal(d):
    f = d.parent / "calib_cam_to_cam.txt"
    line = next(ln for ln in f.read_text().splitlines() if ln.startswith("P_rect_01:"))
    v = line.split()[1:]
    v[0] = f"{float(v[0]) * 1.1:.6e}"
    edit(f, line, "P_rect_01: " + " ".join(v))


def _zero_fy(d):
    f = d.parent / "calib_cam_to_cam.txt"
    line = next(ln for ln in f.read_text().splitlines() if ln.startswith("P_rect_00:"))
    v = line.split()[1:]
    v[5] = "0"
    edit(f, line, "P_rect_00: " + " ".join(v))


CRAFTED = {
    # name: (craft, the file named, what the message says)
    "stamps not UTF-8": (lambda d: stamps_file(d).write_bytes(b"\xff\xfe\x00\x01\n" * N),
                         "image_00/timestamps.txt", "not UTF-8 text"),
    "stamps in 2100": (lambda d: edit(stamps_file(d), "2011-", "2100-"),
                       "image_00/timestamps.txt", "outside"),
    "stamps in 1900": (lambda d: edit(stamps_file(d), "2011-", "1900-"),
                       "image_00/timestamps.txt", "outside"),
    "a negative fraction": (lambda d: edit(stamps_file(d), "25.0", "25.-"),
                            "image_00/timestamps.txt", "line 1"),
    "stamps linked out": (lambda d: _link_out(stamps_file(d)), "image_00/timestamps.txt",
                          "a link out of"),
    "latitude 95": (_latitude("95.0"), "oxts/data/0000000001.txt", "latitude"),
    "latitude -90": (_latitude("-90.0"), "oxts/data/0000000001.txt", "latitude"),
    "no oxts records": (lambda d: [f.unlink() for f in (d / "oxts" / "data").iterdir()],
                        "oxts/data", "no oxts records"),
    "fy zero": (_zero_fy, "calib_cam_to_cam.txt", "P_rect_00"),
    "right focal length": (_right_focal, "calib_cam_to_cam.txt", "P_rect_01"),
}


@pytest.mark.parametrize("name", list(CRAFTED))
def test_a_crafted_raw_drive_is_refused_naming_the_file(tmp_path, name):
    """Each was a traceback (UnicodeDecodeError, struct.error from a stamp past 2038 or before
    1970, math domain error at a pole), a silently wrong log (a negative fraction of a second,
    fy 0, a right camera with another focal length than the left in a "rectified" pair, a
    stamps file read through a link out of the drive) or a misleading message ("6 stamps for
    0 images" for an empty oxts/data)."""
    craft, named, says = CRAFTED[name]
    d = write_drive(tmp_path)
    craft(d)
    with pytest.raises((LogError, CalibrationError), match=says) as err:
        convert(ConvertConfig("kitti", d, tmp_path / "k.mcap"))
    assert named in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "k.mcap").exists()


def _set(f, key, values):
    line = next(ln for ln in f.read_text().splitlines() if ln.startswith(f"{key}:"))
    edit(f, line, f"{key}: {mat(values)}")


@pytest.mark.parametrize("key, values, says", [
    ("K_00", np.zeros(9), "K_00 has focal lengths 0, 0 px"),
    ("R_rect_01", 2 * np.eye(3), "R_rect_01: the rotation is not a rotation matrix"),
])
def test_an_extract_drive_s_raw_camera_is_checked_before_writing(tmp_path, key, values, says):
    """An extract drive's CameraInfo carries K, D, R_rect, P: a K of focal length 0 or an
    R_rect that is no rotation was written into the log, and refused only by teach, naming a
    topic of the log instead of the calibration file."""
    d = write_drive(tmp_path, "extract", oxts=False)
    _set(d.parent / "calib_cam_to_cam.txt", key, values)
    with pytest.raises((LogError, CalibrationError), match=says) as err:
        convert(ConvertConfig("kitti", d, tmp_path / "k.mcap"))
    assert "calib_cam_to_cam.txt" in str(err.value)
    assert not (tmp_path / "k.mcap").exists()


def test_a_renamed_drive_is_told_by_its_image_size(tmp_path):
    """The kind of drive (rectified sync or raw extract) was taken from the folder's name
    alone: an extract drive renamed (or reached through a link named otherwise, with
    --calib) was converted as rectified, its raw images tracked without undistortion. Now
    the image size decides against the calibration's S_rect_00 / S_00, and a name that
    contradicts the size is refused."""
    from vtr_cli.logs.reader import Log
    from vtr_cli.logs.stereo import detect_stereo

    d = write_drive(tmp_path / "a", "extract", oxts=False)
    calib = d.parent / "calib_cam_to_cam.txt"
    link = tmp_path / "my drive"
    link.symlink_to(d)
    convert(ConvertConfig("kitti", link, tmp_path / "k.mcap", calib=calib))
    assert detect_stereo(Log(tmp_path / "k.mcap")).left == "/stereo/left/image_raw"
    named_sync = d.rename(d.parent / "2011_09_26_drive_0001_sync")
    with pytest.raises(LogError, match=r"images are 1392x512 px, but .*S_rect_00 is 1242x375"):
        convert(ConvertConfig("kitti", named_sync, tmp_path / "s.mcap"))
    assert not (tmp_path / "s.mcap").exists()


def test_a_velo_to_cam_rotation_that_is_none_is_refused(tmp_path):
    """calib_velo_to_cam.txt's R scaled by 2 (a damaged file) gave ground truth scaled with
    it; it is refused naming the file."""
    d = write_drive(tmp_path)
    _set(d.parent / "calib_velo_to_cam.txt", "R", 2 * np.eye(3))
    with pytest.raises(LogError, match=r"calib_velo_to_cam\.txt: R: the rotation is not"):
        convert(ConvertConfig("kitti", d, tmp_path / "k.mcap"))


def test_a_fifo_in_a_dataset_is_refused_not_waited_on(tmp_path):
    """A FIFO named timestamps.txt (raw) or calib.txt (odometry) blocked ``vtr convert`` for
    ever; a FIFO named times.txt was silently skipped (stamps made up at 10 Hz). Each is
    refused at once, naming it."""
    d = write_drive(tmp_path / "raw", oxts=False)
    stamps_file(d).unlink()
    os.mkfifo(stamps_file(d))
    one_line(vtr_convert(d, tmp_path / "raw.mcap"), "timestamps.txt", "not a regular file")
    o = odometry(tmp_path / "odo")
    for name in ("calib.txt", "times.txt"):
        (o / name).unlink()
        os.mkfifo(o / name)
        one_line(vtr_convert(o, tmp_path / "odo.mcap"), name, "not a regular file")
        (o / name).unlink()
        (o / name).write_text(ODOMETRY_FILES[name])






@pytest.mark.parametrize("layout", ["raw", "odometry"])
def test_a_frame_of_another_size_is_refused(tmp_path, layout):
    """One left image 100x100 in a drive of 1242x375 ones was written into the log as it was,
    under a CameraInfo of the first frame's size: the log was refused only later, by teach,
    without naming the image."""
    if layout == "raw":
        d = write_drive(tmp_path, oxts=False)
        bad = d / "image_00" / "data" / "0000000002.png"
    else:
        d = odometry(tmp_path / "seq")
        bad = d / "image_0" / "000002.png"
    cv2.imwrite(str(bad), np.full((100, 100), 90, np.uint8))
    with pytest.raises(LogError, match=rf"{bad}: 100x100 px, not the first frame's"):
        convert(ConvertConfig("kitti", d, tmp_path / "k.mcap"))
    assert not (tmp_path / "k.mcap").exists()


def test_oxts_that_end_before_the_images_are_refused(tmp_path):
    """An extract drive logs oxts at 100 Hz; when they stop before the images do, the images
    after the last record all took that record's pose (a ground truth standing still)."""
    d = write_drive(tmp_path, "extract")
    records = sorted((d / "oxts" / "data").iterdir())
    ostamps = (d / "oxts" / "timestamps.txt").read_text().splitlines()
    for f in records[3:]:
        f.unlink()
    (d / "oxts" / "timestamps.txt").write_text("\n".join(ostamps[:3]) + "\n")
    with pytest.raises(LogError, match=r"oxts/timestamps\.txt: no record within"):
        convert(ConvertConfig("kitti", d, tmp_path / "k.mcap"))


# --- what was tried and holds ---------------------------------------------------------------

def _bomb(f):
    import struct
    import zlib

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(
            ">I", zlib.crc32(kind + body))
    f.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 100_000, 100_000,
                                                                   8, 0, 0, 0, 0))
                  + chunk(b"IDAT", zlib.compress(b"\0" * 1000)) + chunk(b"IEND", b""))


def test_crafted_images_and_folders_that_hold(tmp_path):
    """A PNG declaring 100,000 x 100,000 px (refused from its header, before decoding), an
    image linked out of the drive, image_01/ linked out, a frame missing on one side, an extra
    frame on the other: refused naming what; a 16-bit and a colour PNG read as 8-bit gray."""
    cases = {
        "bomb": (lambda d: _bomb(d / "image_00/data/0000000003.png"), LimitError,
                 "exceeds vtr's limit"),
        "image link": (lambda d: (d / "image_00/data/0000000002.png").unlink() or (
            d / "image_00/data/0000000002.png").symlink_to(tmp_path / "x.png"), LogError,
            "a link out of the dataset folder"),
        "folder link": (lambda d: os.symlink((d / "image_01").rename(tmp_path / "img01"),
                                             d / "image_01"), LogError, "a link out of"),
        "missing right": (lambda d: (d / "image_01/data/0000000003.png").unlink(), LogError,
                          "the same PNG frames"),
        "extra right": (lambda d: (d / "image_01/data/0000000099.png").write_bytes(
            (d / "image_01/data/0000000000.png").read_bytes()), LogError, "the same PNG frames"),
    }
    for i, (name, (craft, kind, says)) in enumerate(cases.items()):
        d = write_drive(tmp_path / str(i), oxts=False)
        craft(d)
        with pytest.raises(kind, match=says):
            convert(ConvertConfig("kitti", d, tmp_path / f"{i}.mcap"))
        assert not (tmp_path / f"{i}.mcap").exists(), name
    d = write_drive(tmp_path / "depth", oxts=False)
    cv2.imwrite(str(d / "image_00/data/0000000002.png"), np.full((375, 1242), 40_000, np.uint16))
    cv2.imwrite(str(d / "image_01/data/0000000002.png"), np.full((375, 1242, 3), 90, np.uint8))
    assert convert(ConvertConfig("kitti", d, tmp_path / "depth.mcap")).pairs == N


def test_an_existing_output_unicode_paths_and_a_killed_convert(tmp_path):
    """A space and non-ASCII letters in the dataset and output paths convert; an existing log
    is refused without --force (exit 1, one line) and replaced with it; a convert killed
    (SIGKILL) mid-write leaves no log under the output's name, and the next run writes it."""
    import signal
    import time

    d = write_drive(tmp_path / "Fahrt ü 1", oxts=False)
    frames = 120  # a kill after the first pair leaves most to write, even on a quiet machine
    for cam in ("image_00", "image_01"):
        for k in range(N, frames):
            shutil.copyfile(d / cam / "data" / f"{k % N:010d}.png",
                            d / cam / "data" / f"{k:010d}.png")
        (d / cam / "timestamps.txt").write_text("".join(
            f"2011-09-26 13:02:{10 + k // 10:02d}.{k % 10}00000000\n" for k in range(frames)))
    out = tmp_path / "Ausgabe ö" / "k.mcap"
    out.parent.mkdir()
    assert convert(ConvertConfig("kitti", d, out)).pairs == frames
    with pytest.raises(OutputExistsError, match="--force"):
        convert(ConvertConfig("kitti", d, out))
    one_line(vtr_convert(d, out), str(out), "--force")
    out.unlink()
    p = subprocess.Popen([*VTR, "convert", "kitti", str(d), "--out", str(out)],
                         stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while p.poll() is None and time.monotonic() - t0 < 60:  # killed once writing has begun
        if any(f.stat().st_size > 0 for f in out.parent.iterdir()):
            break
        time.sleep(0.005)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    time.sleep(0.1)
    assert not out.exists()  # at most a hidden temporary file, never a half-written log
    assert convert(ConvertConfig("kitti", d, out)).pairs == frames
    assert sorted(os.listdir(out.parent)) == ["k.mcap"]  # the stale temporary cleaned up


# --- repeat on recorded logs ----------------------------------------------------------------
