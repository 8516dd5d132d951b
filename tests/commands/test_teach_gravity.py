"""Issue 12 defect 7: teach turns the map so that z is up when the log's IMU gives gravity,
and says in map.json when it cannot (errors are then taken in the first base_link's plane)."""

import math

import numpy as np
from rosbags.typesys import Stores, get_typestore

from vtr_cli.commands.teach import GRAVITY_MPS2, IMU_TYPE, gravity_alignment
from vtr_cli.geometry import quat_from_matrix
from vtr_cli.logs.reader import open_log
from vtr_cli.logs.writer import LogWriter

T0 = 1_000_000_000  # the first image's stamp (ns)


def rot_x(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def imu_log(path, up_in_base, R_base_imu=None, jerk=0.0, tf=True, q_imu=None, extra_tf=()):
    """A log with a 200 Hz IMU (frame imu_link, placed by /tf_static) at rest: its
    accelerometer reads gravity's reaction, ``up_in_base`` (unit, base_link) seen in imu_link,
    plus noise, and ``jerk`` m/s^2 of alternating acceleration along base_link x."""
    msgdef = get_typestore(Stores.ROS2_HUMBLE).generate_msgdef(IMU_TYPE, ros_version=2)[0]
    R_base_imu = np.eye(3) if R_base_imu is None else R_base_imu
    rng = np.random.default_rng(0)
    with LogWriter(path) as out:
        out.register({IMU_TYPE: msgdef})
        if tf:
            out.tf_static(T0, [("base_link", "imu_link", (0.1, 0.0, 0.2),
                                q_imu or tuple(quat_from_matrix(R_base_imu))), *extra_tf])
        for k in range(-50, 300):
            t = T0 + k * 5_000_000
            f = GRAVITY_MPS2 * np.asarray(up_in_base) + [jerk * (-1) ** k, 0, 0]
            a = R_base_imu.T @ f + rng.normal(0, 0.05, 3)
            zero9 = [0.0] * 9
            out.write("/imu", IMU_TYPE, t, {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9},
                           "frame_id": "imu_link"},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                "orientation_covariance": zero9, "angular_velocity": {"x": 0.0, "y": 0.0, "z": 0.0},
                "angular_velocity_covariance": zero9,
                "linear_acceleration": {"x": a[0], "y": a[1], "z": a[2]},
                "linear_acceleration_covariance": zero9})
    return open_log(path)


def test_a_tilted_start_is_turned_level_with_the_imu_mounted_askew(tmp_path):
    """base_link rolled 8 deg at the start (up is tilted in it), the IMU mounted at 30 deg:
    the map's z is then up within the accelerometer noise's 0.05 m/s^2 / sqrt(200) (0.03 deg
    after averaging a second), and yaw is kept."""
    up = rot_x(8.0).T @ [0.0, 0.0, 1.0]  # world up seen from a base_link rolled by 8 deg
    log = imu_log(tmp_path / "imu.mcap", up, R_base_imu=rot_x(30.0) @ np.diag([1.0, -1, -1]))
    R, rec = gravity_alignment(log, T0)
    assert rec["aligned"] and rec["imu_topic"] == "/imu" and rec["samples"] == 201
    assert abs(rec["tilt_deg"] - 8.0) < 0.05
    np.testing.assert_allclose(R @ up, [0, 0, 1], atol=math.radians(0.05))
    assert abs((R @ [1.0, 0, 0])[1]) < 1e-3  # no yaw: the map's x is the start's heading


def test_without_gravity_the_map_says_it_is_not_aligned(tmp_path):
    up = np.array([0.0, 0.0, 1.0])
    cases = {"no IMU": imu_log(tmp_path / "a.mcap", up, tf=False).path,
             "accelerating": imu_log(tmp_path / "b.mcap", up, jerk=3.0).path}
    R, rec = gravity_alignment(open_log(cases["accelerating"]), T0)
    assert not rec["aligned"] and "not gravity alone" in rec["note"]
    R, rec = gravity_alignment(open_log(cases["no IMU"]), T0)
    assert not rec["aligned"] and "no /tf_static from 'imu_link'" in rec["note"]
    np.testing.assert_array_equal(R, np.eye(3))
    assert "x-y plane of base_link where teach began" in rec["note"]


def test_a_bad_transform_off_the_imus_chain_does_not_stop_teach(tmp_path):
    """Review 2: a /tf_static transform of another frame with a zero quaternion stopped teach
    even with --extrinsic (which its error message advises): gravity_alignment checked every
    transform. Only the chain from the IMU's frame to base_link is checked now; a bad one on it
    leaves the map unaligned, saying which transform, since --extrinsic cannot mend it."""
    up = np.array([0.0, 0.0, 1.0])
    zero = ("base_link", "lidar", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    R, rec = gravity_alignment(imu_log(tmp_path / "a.mcap", up, extra_tf=[zero]), T0)
    assert rec["aligned"]
    R, rec = gravity_alignment(imu_log(tmp_path / "b.mcap", up, q_imu=(0.0, 0.0, 0.0, 0.0)), T0)
    assert not rec["aligned"] and "base_link -> imu_link" in rec["note"]
    np.testing.assert_array_equal(R, np.eye(3))


def test_a_sim_log_without_imu_says_so_in_map_json(sim_teach):
    from vtr_cli.store.mapstore import load_map

    g = load_map(sim_teach / "map").info.source["gravity"]
    assert g["aligned"] is False and g["imu_topic"] is None and "no IMU" in g["note"]


def test_teach_turns_the_whole_taught_path_by_the_alignment(tmp_path, monkeypatch):
    """Eight KITTI frames taught twice, the second time with gravity found 8 deg off: every
    vertex pose is the first teach's turned by that rotation (the VO is unchanged by where the
    map's axes point), and map.json says it is aligned."""
    import shutil

    import vtr_cli.commands.teach as teach_mod
    from tests.helpers.paths import shared
    from vtr_cli.commands.convert import ConvertConfig, convert
    from vtr_cli.commands.teach import TeachConfig, teach
    from vtr_cli.store.mapstore import load_map

    src, dst = shared("kitti-straight"), tmp_path / "k"
    for sub in ("image_l", "image_r"):
        (dst / sub).mkdir(parents=True)
        for f in sorted((src / sub).iterdir())[:8]:
            shutil.copyfile(f, dst / sub / f.name)
    shutil.copyfile(src / "calib.txt", dst / "calib.txt")
    convert(ConvertConfig("kitti", dst, tmp_path / "k.mcap"))
    teach(TeachConfig(map_dir=tmp_path / "plain", log=tmp_path / "k.mcap"))
    R = rot_x(8.0)
    monkeypatch.setattr(teach_mod, "gravity_alignment",
                        lambda log, first_ns: (R, {"aligned": True, "note": "test"}))
    teach(TeachConfig(map_dir=tmp_path / "up", log=tmp_path / "k.mcap"))
    a, b = load_map(tmp_path / "plain"), load_map(tmp_path / "up")
    assert len(a.vertices) == len(b.vertices) > 4
    assert b.info.source["gravity"]["aligned"] and not a.info.source["gravity"]["aligned"]
    for i in range(len(a.vertices)):
        Ta, Tb = a.vertices.T_map_vertex(i), b.vertices.T_map_vertex(i)
        np.testing.assert_allclose(Tb[:3, 3], R @ Ta[:3, 3], atol=1e-6)
        np.testing.assert_allclose(Tb[:3, :3], R @ Ta[:3, :3], atol=1e-6)
