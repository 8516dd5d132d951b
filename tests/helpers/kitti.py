"""KITTI for tests: a raw drive folder laid out as the devkit does (built in tmp_path), and
kitti-straight of ../shared/data: its odd frames as a log, its truth, a repeat on its map."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import cv2
import numpy as np

from tests.helpers.logs import crafted_stereo_log
from tests.helpers.paths import shared
from vtr_cli.commands.convert import ConvertConfig, convert
from vtr_cli.datasets.common import R_BASE_OPTICAL
from vtr_cli.geometry import rotation_from_quat
from vtr_cli.logs.reader import Log

FX, CX, CY, BASELINE = 721.5377, 609.5593, 172.854, 0.5372  # 2011_09_26's P_rect_00/01
W, H, N = 1242, 375, 6  # the rectified size of 2011_09_26 (K's principal point lies inside)
LAT0, LON0 = 49.011, 8.423  # Karlsruhe
R_IMU_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # cam in imu
T_IMU_CAM = np.array([1.1, -0.3, 0.7])  # m: the camera's position in the IMU frame


def mat(v) -> str:
    return " ".join(f"{x:.12e}" for x in np.ravel(v))


def imu_path(k: int) -> tuple[float, float, float, float]:
    """x east, y north (m), altitude (m), yaw (rad) of the IMU at frame k: a gentle left arc."""
    yaw = 0.3 + 0.05 * k
    return 10.0 * k * math.cos(yaw), 10.0 * k * math.sin(yaw), 115.0 + 0.1 * k, yaw


def write_drive(root, kind="sync", oxts=True, cx_right=CX):
    date = root / "2011_09_26"
    d = date / f"2011_09_26_drive_0001_{kind}"
    rng = np.random.default_rng(0)
    P0 = [[FX, 0, CX, 0], [0, FX, CY, 0], [0, 0, 1, 0]]
    P1 = [[FX, 0, cx_right, -FX * BASELINE], [0, FX, CY, 0], [0, 0, 1, 0]]
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    for cam, P in (("00", P0), ("01", P1)):
        lines += [f"S_{cam}: 1.392000e+03 5.120000e+02",
                  f"K_{cam}: {mat(np.array(P)[:, :3])}", f"D_{cam}: {mat(np.zeros(5))}",
                  f"R_{cam}: {mat(np.eye(3))}", f"T_{cam}: {mat(np.zeros(3))}",
                  f"S_rect_{cam}: {W:.6e} {H:.6e}", f"R_rect_{cam}: {mat(np.eye(3))}",
                  f"P_rect_{cam}: {mat(P)}"]
    date.mkdir(parents=True)
    (date / "calib_cam_to_cam.txt").write_text("\n".join(lines) + "\n")
    # imu -> velo: identity; velo -> cam: the inverse of the camera's pose in the IMU frame
    (date / "calib_imu_to_velo.txt").write_text(
        f"calib_time: x\nR: {mat(np.eye(3))}\nT: {mat(np.zeros(3))}\n")
    (date / "calib_velo_to_cam.txt").write_text(
        f"calib_time: x\nR: {mat(R_IMU_CAM.T)}\nT: {mat(-R_IMU_CAM.T @ T_IMU_CAM)}\n"
        "delta_f: 0 0\ndelta_c: 0 0\n")
    stamps = [f"2011-09-26 13:02:25.{100_000_000 * k + 964389:09d}" for k in range(N)]
    w, h = (W, H) if kind == "sync" else (1392, 512)  # rectified (S_rect_xx) or raw (S_xx)
    for cam in ("image_00", "image_01"):
        (d / cam / "data").mkdir(parents=True)
        (d / cam / "timestamps.txt").write_text("\n".join(stamps) + "\n")
        for k in range(N):
            cv2.imwrite(str(d / cam / "data" / f"{k:010d}.png"),
                        rng.integers(0, 255, (h, w), dtype=np.uint8))
    if oxts:
        (d / "oxts" / "data").mkdir(parents=True)
        (d / "oxts" / "timestamps.txt").write_text("\n".join(stamps) + "\n")
        er, scale = 6378137.0, math.cos(math.radians(LAT0))
        mx0 = scale * math.radians(LON0) * er
        my0 = scale * er * math.log(math.tan(math.radians(90 + LAT0) / 2))
        for k in range(N):
            x, y, alt, yaw = imu_path(k)
            # the inverse of the devkit's Mercator projection
            lon = math.degrees((mx0 + x) / (scale * er))
            lat = math.degrees(2 * math.atan(math.exp((my0 + y) / (scale * er)))) - 90
            rec = [lat, lon, alt, 0.0, 0.0, yaw] + [0.0] * 24
            (d / "oxts" / "data" / f"{k:010d}.txt").write_text(" ".join(map(repr, rec)))
    return d


def truth(log):
    out = []
    for m in Log(log).messages(["/ground_truth/pose"]):
        p, q = m.msg.pose.position, m.msg.pose.orientation
        T = np.eye(4)
        T[:3, :3] = rotation_from_quat(q.x, q.y, q.z, q.w)
        T[:3, 3] = (p.x, p.y, p.z)
        out.append(T)
    return out


def crafted_odd_log(tmp_path, craft):
    """kitti-straight's odd frames (a repeat of the even frames' map) as a log, each frame's
    (stamp_ns, left, right) list passed through ``craft`` first."""

    convert(ConvertConfig("kitti", shared("kitti-straight"), tmp_path / "odd.mcap", first=1,
                          every=2))
    return crafted_stereo_log(tmp_path / "odd.mcap", tmp_path / "crafted.mcap", craft)


def kitti_base(stamp_ns):
    """base_link (REP 103, at the left camera) of kitti-straight's frame at ``stamp_ns`` in
    the first frame's, from poses.txt."""
    from vtr_cli.datasets.kitti import STAMP_ORIGIN_NS

    poses = np.loadtxt(shared("kitti-straight") / "poses.txt").reshape(-1, 3, 4)
    C = np.eye(4)
    C[:3, :3] = R_BASE_OPTICAL
    T = np.vstack([poses[round((int(stamp_ns) - STAMP_ORIGIN_NS) / 1e8)], [0, 0, 0, 1]])
    return C @ T @ C.T


def repeat_on(vmap_dir, log):
    """Trial 1 of ``log`` on a copy of the map (beside the log: the shared map gains neither
    trials nor experiences, so no test sees another's): the result and its steps."""
    from vtr_cli.commands.repeat import RepeatConfig, repeat
    from vtr_cli.store.mapstore import load_map
    from vtr_cli.store.trials import read_steps

    m = shutil.copytree(vmap_dir, Path(log).parent / "repeat-map")
    r = repeat(RepeatConfig(map_dir=m, trial=1, log=log))
    return r, read_steps(load_map(m), 1)


def truth_speed_max(steps) -> float:
    """The fastest frame-to-frame speed of the truth over the steps' stamps (m/s)."""
    xy = np.array([kitti_base(s)[:2, 3] for s in steps["stamp_ns"]])
    return float(np.max(np.linalg.norm(np.diff(xy, axis=0), axis=1)
                        / np.diff(steps["stamp_ns"]) * 1e9))


# the vision speed (a weighted mean of fix-to-fix speeds) exceeds the truth's fastest by at
# most two fixes' error over one frame: 2 x 3 cm (issue 12's relocalization median) / 0.2 s
SPEED_NOISE_MPS = 0.5


P0 = "7.188560e+02 0 6.071928e+02 0 0 7.188560e+02 1.852157e+02 0 0 0 1 0"  # KITTI 05's


P1 = "7.188560e+02 0 6.071928e+02 -3.861448e+02 0 7.188560e+02 1.852157e+02 0 0 0 1 0"


ODOMETRY_FILES = {"calib.txt": f"P0: {P0}\nP1: {P1}\nP2: {P0}\nP3: {P1}\n",
                  "times.txt": "".join(f"{0.1 * k:e}\n" for k in range(N)),
                  "poses.txt": "".join(f"1 0 0 0 0 1 0 0 0 0 1 {0.8 * k}\n" for k in range(N))}


def odometry(d):
    """A KITTI odometry sequence folder (image_0/ image_1/ calib.txt times.txt poses.txt)."""
    rng = np.random.default_rng(1)
    for sub in ("image_0", "image_1"):
        (d / sub).mkdir(parents=True)
        for k in range(N):
            cv2.imwrite(str(d / sub / f"{k:06d}.png"),
                        rng.integers(0, 255, (370, 1226), dtype=np.uint8))
    for name, text in ODOMETRY_FILES.items():
        (d / name).write_text(text)
    return d
