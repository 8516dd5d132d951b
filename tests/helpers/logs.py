"""Stereo logs written for tests: by mcap_ros2's writer directly (not vtr's), or crafted from
another log's frames by vtr's own writer; the truth a log carries."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer

from vtr_cli.geometry import rotation_from_quat
from vtr_cli.logs.messages import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, MSGDEFS, header
from vtr_cli.logs.poses import read_poses
from vtr_cli.logs.reader import Log, open_log
from vtr_cli.logs.writer import camera_info_fields


def crafted_stereo_log(src: Path, out: Path, craft, info=None) -> Path:
    """The rectified stereo pairs of log ``src`` written to ``out`` (images and camera_info
    only: no odometry, no ground truth), the list of (stamp_ns, left, right) passed through
    ``craft`` first, and each pair's CameraInfo fields through ``info(k, side, fields)``: a
    crafted log built by the project's own writer."""
    from vtr_cli.logs.reader import open_log
    from vtr_cli.logs.stereo import StereoOptions, StereoStream, choose_stereo
    from vtr_cli.logs.writer import LogWriter, camera_info_fields

    log = open_log(src)
    topics, cal = choose_stereo(log, StereoOptions())
    infos = {"left": camera_info_fields(cal.width, cal.height, cal.fx_px, cal.fy_px, cal.cx_px,
                                        cal.cy_px),
             "right": camera_info_fields(cal.width, cal.height, cal.fx_px, cal.fy_px, cal.cx_px,
                                         cal.cy_px, -cal.fx_px * cal.baseline_m)}
    frames = craft([(f.stamp_ns, f.left, f.right) for f in StereoStream(log, topics, cal)])
    with LogWriter(out) as w:
        for k, (stamp, left, right) in enumerate(frames):
            for side, img in (("left", left), ("right", right)):
                frame = f"stereo_{side}_optical"
                fields = infos[side] if info is None else info(k, side, dict(infos[side]))
                w.camera_info(f"/stereo/{side}/camera_info", stamp, frame, fields)
                w.image(f"/stereo/{side}/image_rect", stamp, frame, img, None)
    return out


def write_log(path, *, n=5, left="/stereo/left/image_raw", right="/stereo/right/image_raw",
              baseline=0.12, right_offset_ns=0, drop_right=(), right_size=(40, 30),
              info=True, compression=CompressionType.ZSTD, encoding="mono8", size=(40, 30),
              crcs=True):
    """A stereo log written with mcap_ros2.writer directly (not vtr's LogWriter); ``crcs``
    False: without chunk CRCs (MCAP allows it), as a writer that wrote damaged data would."""
    rng = np.random.default_rng(1)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=compression,  # many chunks, as in real logs
                   enable_crcs=crcs)
        img_s = w.register_msgdef(IMAGE, MSGDEFS[IMAGE])
        info_s = w.register_msgdef(CAMERA_INFO, MSGDEFS[CAMERA_INFO])
        for k in range(n):
            t = 1_000_000_000 + k * 100_000_000
            for topic, (wd, ht), dt in ((left, size, 0), (right, right_size, right_offset_ns)):
                if topic == right and k in drop_right:
                    continue
                img = rng.integers(0, 255, (ht, wd), dtype=np.uint8)
                w.write_message(topic, img_s, {
                    "header": header(t + dt, "cam"), "height": ht, "width": wd,
                    "encoding": encoding, "is_bigendian": 0, "step": wd, "data": img.tobytes()},
                    log_time=t + dt)
                if info:
                    ns = topic.rsplit("/", 1)[0]
                    tx = -50.0 * baseline if topic == right else 0.0
                    w.write_message(f"{ns}/camera_info", info_s, {
                        "header": header(t + dt, "cam"),
                        **camera_info_fields(wd, ht, 50.0, 50.0, 20.0, 15.0, tx)}, log_time=t + dt)
        w.finish()
    return path


W, H = 40, 30


MONO8 = b"\x06\x00\x00\x00mono8\x00"  # the CDR string field "encoding" of an Image


def corrupt_log(path, which=(2, 6)):
    """A 6-pair log whose images number ``which`` (in file order) have a garbage string length,
    as its writer stored them (no chunk CRC: with one, damage after writing is an error of the
    whole chunk, tests/logs/test_reader.py)."""
    data = bytearray(write_log(path, n=6, compression=CompressionType.NONE, crcs=False)
                     .read_bytes())
    starts, i = [], data.find(MONO8)
    while i >= 0:
        starts.append(i)
        i = data.find(MONO8, i + 1)
    assert len(starts) == 12
    for k in which:
        data[starts[k]:starts[k] + 4] = b"\xff\xff\xff\x7f"
    path.write_bytes(bytes(data))
    return path


def _image(rng, side: str, t: int) -> dict:
    img = rng.integers(0, 255, (H, W), dtype=np.uint8)
    return {"header": header(t, f"{side}_cam"), "height": H, "width": W, "encoding": "mono8",
            "is_bigendian": 0, "step": W, "data": img.tobytes()}


def stereo_log(path: Path, *, n: int = 4, image=None, info=None, image_type: str = IMAGE,
               image_msgdef: str | None = None, right_offset_ns: int = 0,
               compression: CompressionType = CompressionType.ZSTD, extra=None) -> Path:
    """A small stereo log written by mcap_ros2's writer; ``image(rng, side, t)`` and
    ``info(side)`` replace the image fields or update the CameraInfo fields."""
    rng = np.random.default_rng(3)
    suffix = "/compressed" if image_type == COMPRESSED_IMAGE else ""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=compression)
        img_s = w.register_msgdef(image_type, image_msgdef or MSGDEFS[image_type])
        info_s = w.register_msgdef(CAMERA_INFO, MSGDEFS[CAMERA_INFO])
        for k in range(n):
            t = 1_000_000_000 + k * 100_000_000
            for side, dt in (("left", 0), ("right", right_offset_ns)):
                fields = (image or _image)(rng, side, t + dt)
                w.write_message(f"/stereo/{side}/image_raw{suffix}", img_s, fields,
                                log_time=t + dt)
                ci = camera_info_fields(W, H, 50.0, 50.0, 20.0, 15.0,
                                        -6.0 if side == "right" else 0.0)
                ci.update(info(side) if info else {})
                w.write_message(f"/stereo/{side}/camera_info", info_s,
                                {"header": header(t + dt, f"{side}_cam"), **ci}, log_time=t + dt)
        if extra:
            extra(w)
        w.finish()
    return path


def mcap_chunk_listed(path: Path, times: int, chunk_length: int | None = None) -> Path:
    """An MCAP (the reference writer) of one chunk of 1,000 String messages whose summary lists
    that chunk ``times`` times (the writer's chunk indexes repeated before it writes them), each
    listing saying the chunk takes ``chunk_length`` bytes (None: what it takes): the mcap
    library reads a chunk once per listing, each message yielded again."""
    import dataclasses

    from mcap.writer import Writer as McapWriter
    from rosbags.typesys import Stores, get_typestore

    ros2, string = get_typestore(Stores.ROS2_HUMBLE), "std_msgs/msg/String"
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start("ros2", "hostile")
        s = w.register_schema(string, "ros2msg", b"string data\n")
        c = w.register_channel("/chatter", "cdr", s)
        for k in range(1000):
            w.add_message(c, log_time=10**9 + k, publish_time=10**9 + k, data=bytes(
                ros2.serialize_cdr(ros2.types[string](data=f"m{k}" * 100), string)))
        w._Writer__finalize_chunk()  # the one chunk, its index made
        (index,) = w._Writer__chunk_indices
        if chunk_length is not None:
            index = dataclasses.replace(index, chunk_length=chunk_length)
        w._Writer__chunk_indices[:] = [index] * times
        w.finish()
    return path


def truth_at(log_path, stamps):
    """Ground-truth base_link poses (4x4) at the given stamps, relative to the first."""
    gt = {}
    for m in Log(log_path).messages(["/ground_truth/pose"]):
        p = m.msg.pose
        T = np.eye(4)
        T[:3, :3] = rotation_from_quat(p.orientation.x, p.orientation.y, p.orientation.z,
                                       p.orientation.w)
        T[:3, 3] = (p.position.x, p.position.y, p.position.z)
        gt[m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec] = T
    first = np.linalg.inv(gt[int(stamps[0])])
    return [first @ gt[int(s)] for s in stamps]


# the vision speed is a low pass (weight dt / 0.5 s = 0.2 at the simulator's 10 Hz) of
# fix-to-fix speeds, each off by at most two fixes' error (issue 12's 3 cm median) over 0.1 s
SIM_SPEED_NOISE_MPS = 0.2 * 2 * 0.03 / 0.1


def speed_error_mps(log, steps) -> float:
    """The largest difference of a localized step's speed from the truth's (the log's
    /ground_truth/pose between steps), past the first second (the low pass starts at 0 m/s)."""
    truth = read_poses(open_log(log), "/ground_truth/pose")
    xy = truth.at_all(steps["stamp_ns"].to_numpy(dtype=np.int64))[:, :2, 3]
    true_speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.diff(steps["stamp_ns"]) * 1e9
    fixed = (steps["status"] == "localized").to_numpy()[1:].copy()
    fixed[:10] = False
    return float(np.abs(steps["speed_mps"].to_numpy()[1:][fixed] - true_speed[fixed]).max())
