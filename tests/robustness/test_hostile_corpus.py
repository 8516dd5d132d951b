"""The hostile corpus (issue 16): crafted and damaged logs, calibration files, dataset folders,
maps, trials and option values, each built here in tmp_path (logs by the reference writers
``mcap`` / ``mcap-ros2-support``, images by OpenCV, YAML by PyYAML; maps by vtr's teach, then
edited by hand as a user or an attacker would).

Every case must end with exit 1 (or 2 for an option value), exactly one error line that names
the file (or option) and what is wrong, no traceback, a peak memory under 300 MB measured in the
case's own process, and nothing created, changed or deleted anywhere under the corpus folder,
which holds every input and the "outside" files that links point to.

The fast run forks each case from one process that imported vtr (the peak then includes the
inherited modules); VTR_TEST_ALL=1 starts every case as a fresh ``vtr`` process.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
import zstandard
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from tests.helpers.bags import write_ros1_parts
from tests.helpers.hostile import PEAK_LIMIT_MB
from tests.helpers.logs import H, W, stereo_log
from tests.helpers.marks import FULL
from tests.helpers.scenarios import SMALL_SCENARIO
from tests.robustness.hostile_runner import TIMEOUT_S, record_results
from vtr_cli.commands.repeat import RepeatConfig, repeat
from vtr_cli.commands.teach import TeachConfig, teach
from vtr_cli.logs.messages import (
    COMPRESSED_IMAGE,
    IMAGE,
    MSGDEFS,
    ODOMETRY,
    TF_MESSAGE,
    header,
)


def png_bomb(rng, side, t) -> dict:
    """A 5 KB CompressedImage claiming 20000 x 20000 16-bit RGBA pixels (issue 16 item 1)."""
    ihdr = struct.pack(">IIBBBBB", 20000, 20000, 16, 6, 0, 0, 0)
    idat = zlib.compress(b"\0" * 200_000, 9)
    data = (b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr
            + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
            + struct.pack(">I", len(idat)) + b"IDAT" + idat
            + struct.pack(">I", zlib.crc32(b"IDAT" + idat)))
    return {"header": header(t, side), "format": "png", "data": data}


def jpeg_claiming(width: int, height: int):
    base = cv2.imencode(".jpg", np.zeros((8, 8), np.uint8))[1].tobytes()
    at = base.index(b"\xff\xc0")
    data = base[:at + 5] + struct.pack(">HH", height, width) + base[at + 9:]
    return lambda rng, side, t: {"header": header(t, side), "format": "jpeg", "data": data}


def float_tiff(rng, side, t) -> dict:
    tif = cv2.imencode(".tiff", np.full((H, W), 1e30, np.float32))[1].tobytes()
    return {"header": header(t, side), "format": "tiff", "data": tif}


def raw_claiming(width: int, height: int, encoding: str = "rgba16"):
    return lambda rng, side, t: {"header": header(t, side), "height": height, "width": width,
                                 "encoding": encoding, "is_bigendian": 0, "step": width * 8,
                                 "data": b"\0" * 64}


def image_without_header(rng, side, t) -> dict:
    return {"height": H, "width": W, "encoding": "mono8", "is_bigendian": 0, "step": W,
            "data": bytes(W * H)}


NO_HEADER_IMAGE = ("uint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
                   "uint32 step\nuint8[] data\n")


def odometry(q, topic="/odom"):
    def extra(w):
        s = w.register_msgdef(ODOMETRY, MSGDEFS[ODOMETRY])
        cov = [0.0] * 36
        for k in range(4):
            t = 1_000_000_000 + k * 100_000_000
            w.write_message(topic, s, {
                "header": header(t, "odom"), "child_frame_id": "base_link",
                "pose": {"pose": {"position": {"x": 0.1 * k, "y": 0.0, "z": 0.0},
                                  "orientation": dict(zip("xyzw", q, strict=True))},
                         "covariance": cov},
                "twist": {"twist": {"linear": {"x": 0.0, "y": 0.0, "z": 0.0},
                                    "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                          "covariance": cov}}, log_time=t)
    return extra


def tf_static(q):
    """/tf_static from base_link to the left camera's frame with rotation ``q`` (xyzw)."""
    def extra(w):
        s = w.register_msgdef(TF_MESSAGE, MSGDEFS[TF_MESSAGE])
        w.write_message("/tf_static", s, {"transforms": [{
            "header": header(1_000_000_000, "base_link"), "child_frame_id": "left_cam",
            "transform": {"translation": {"x": 0.1, "y": 0.0, "z": 0.5},
                          "rotation": dict(zip("xyzw", q, strict=True))}}]},
            log_time=1_000_000_000)
    return extra


def raw_mcap(path: Path, build) -> Path:
    """A file from the plain mcap writer (schemas, channels, chunks as given)."""
    with open(path, "wb") as f:
        w = McapWriter(f, compression=CompressionType.NONE)
        w.start("ros2", "hostile")
        build(w)
        w.finish()
    return path


def flip_in_chunk(src: Path, dst: Path) -> Path:
    """One bit flipped in a message payload of an uncompressed log (its chunk CRC then
    disagrees)."""
    data = bytearray(src.read_bytes())
    at = data.index(struct.pack("<d", 50.0))  # fx of the first CameraInfo
    data[at + 6] ^= 0x10
    dst.write_bytes(bytes(data))
    return dst


# --- datasets ---------------------------------------------------------------------------------

def kitti(root: Path, *, times=None, poses=None, calib=None, n: int = 4) -> Path:
    rng = np.random.default_rng(4)
    for cam in ("image_0", "image_1"):
        (root / cam).mkdir(parents=True)
        for i in range(n):
            cv2.imwrite(str(root / cam / f"{i:06d}.png"),
                        rng.integers(0, 255, (H, W), dtype=np.uint8))
    P0 = "50 0 20 0 0 50 15 0 0 0 1 0"
    P1 = "50 0 20 -6 0 50 15 0 0 0 1 0"
    (root / "calib.txt").write_text(calib if calib is not None else f"P0: {P0}\nP1: {P1}\n")
    if times is not None:
        (root / "times.txt").write_text(times)
    if poses is not None:
        (root / "poses.txt").write_text(poses)
    return root


def _sensor_yaml(T_BS=None, **over) -> str:
    doc = {"sensor_type": "camera", "rate_hz": 20, "resolution": [W, H],
           "camera_model": "pinhole", "intrinsics": [50.0, 50.0, 20.0, 15.0],
           "distortion_model": "radial-tangential",
           "distortion_coefficients": [0.0, 0.0, 0.0, 0.0],
           "T_BS": {"cols": 4, "rows": 4, "data": T_BS or np.eye(4).ravel().tolist()}}
    doc.update(over)
    return "%YAML:1.0\n" + yaml.safe_dump(doc)


def euroc(root: Path, *, rows=None, T_BS1=None, truth=None, sensor1=None) -> Path:
    rng = np.random.default_rng(5)
    for c in (0, 1):
        cam = root / "mav0" / f"cam{c}"
        (cam / "data").mkdir(parents=True)
        names = []
        for i in range(4):
            t = 1_403_636_579_763_555_584 + i * 50_000_000
            cv2.imwrite(str(cam / "data" / f"{t}.png"),
                        rng.integers(0, 255, (H, W), dtype=np.uint8))
            names.append(f"{t},{t}.png")
        if c == 1 and rows is not None:
            names = rows
        (cam / "data.csv").write_text("#timestamp [ns],filename\n" + "\n".join(names) + "\n")
        T = np.eye(4)
        T[0, 3] = 0.11 * c
        if c == 1 and T_BS1 is not None:
            T = np.asarray(T_BS1, dtype=float)
        text = sensor1 if (c == 1 and sensor1 is not None) else _sensor_yaml(T.ravel().tolist())
        (cam / "sensor.yaml").write_text(text)
    if truth is not None:
        gt = root / "mav0" / "state_groundtruth_estimate0"
        gt.mkdir()
        (gt / "data.csv").write_text("#timestamp,x,y,z,qw,qx,qy,qz\n" + truth)
    return root


def ros_camera_yaml(path: Path, width="40", d="[0, 0, 0, 0, 0]",
                    p="[50, 0, 20, 0, 0, 50, 15, 0, 0, 0, 1, 0]",
                    k="[50, 0, 20, 0, 50, 15, 0, 0, 1]", model="plumb_bob") -> Path:
    text = (f"image_width: {width}\nimage_height: {H}\ncamera_name: cam\n"
            f"camera_matrix: {{rows: 3, cols: 3, data: {k}}}\n"
            f"distortion_model: {model}\n"
            f"distortion_coefficients: {{rows: 1, cols: {d.count(',') + 1}, data: {d}}}\n"
            "rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}\n"
            f"projection_matrix: {{rows: 3, cols: 4, data: {p}}}\n")
    path.write_text(text)
    return path


# --- maps -------------------------------------------------------------------------------------

def edit_json(path: Path, **changes) -> None:
    """Change fields of a vtr JSON document; drop its checksum (the format allows none)."""
    doc = json.loads(path.read_text())
    doc.pop("sha256", None)
    for k, v in changes.items():
        if "." in k:
            outer, inner = k.split(".", 1)
            doc[outer][inner] = v
        else:
            doc[k] = v
    path.write_text(json.dumps(doc))


def edit_table_header(path: Path, **changes) -> None:
    first, rest = path.read_text().split("\n", 1)
    meta = json.loads(first[2:])
    meta.pop("sha256", None)
    meta.update(changes)
    path.write_text("# " + json.dumps(meta) + "\n" + rest)


def deflated_experiences(m: Path, per: int = 64, features: int = 4000) -> None:
    """The map ``m`` (of keyframes) given ``per`` experiences of ``features`` features at each
    vertex, every one within the index's bounds, in one block of zeros deflated to about 1 MB
    (zipfile writes the .npy members in pieces: the block is never in memory here)."""
    import zipfile

    doc = json.loads((m / "map.json").read_text())
    n_v = int(doc["num_vertices"])
    ids = list(range(n_v * per))
    (m / "experiences").mkdir()
    (m / "experiences" / "index.json").write_text(json.dumps({
        "format": "vtr-experiences", "version": 1, "map_id": doc["map_id"], "block_size": 64,
        "next_id": len(ids), "experiences": [
            {"id": i, "vertex": i // per, "trial": 1, "features": features,
             "matched_frames": 0, "last_matched_trial": 1} for i in ids]}))
    n = len(ids) * features
    arrays = {"format": np.array("vtr-experiences"), "version": np.array(1),
              "map_id": np.array(doc["map_id"]), "ids": np.array(ids, np.int64),
              "vertex": np.array([i // per for i in ids], np.int64),
              "offsets": np.arange(len(ids) + 1, dtype=np.int64) * features,
              "T_vertex_keyframe": np.tile(np.eye(4), (len(ids), 1, 1))}
    big = {"uv": (np.float32, (n, 2)), "desc": (np.uint8, (n, 32)), "xyz": (np.float32, (n, 3)),
           "level": (np.uint8, (n,)), "size": (np.float32, (n,)),
           "response": (np.float32, (n,))}
    with zipfile.ZipFile(m / "experiences" / "block_000000.npz", "w",
                         zipfile.ZIP_DEFLATED) as z:
        for name, a in arrays.items():
            with z.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, a)
        for name, (dtype, shape) in big.items():
            with z.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array_header_1_0(f, {
                    "descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                    "fortran_order": False, "shape": shape})
                left = int(np.prod(shape)) * np.dtype(dtype).itemsize
                zeros = bytes(16 * 2**20)
                while left:
                    f.write(zeros[:min(left, len(zeros))])
                    left -= min(left, len(zeros))


@pytest.fixture(scope="module")
def corpus(tmp_path_factory, sim_teach):
    """Build every case; return (root, cases): a case is (id, args, what its error must name)."""
    root = tmp_path_factory.mktemp("hostile")
    outside = root / "outside"
    outside.mkdir()
    (outside / "victim.txt").write_text("precious")
    (outside / "folder").mkdir()
    scen = root / "s.toml"
    scen.write_text(SMALL_SCENARIO)
    base = root / "basemap"
    teach(TeachConfig(map_dir=base, scenario_path=scen))
    for t in (1, 2):
        repeat(RepeatConfig(map_dir=base, scenario_path=scen, trial=t))
    cases: list[tuple[str, list, str]] = []

    def case(cid: str, args: list, names: str) -> None:
        cases.append((cid, [str(a) for a in args], names))

    def log(name: str, **kw) -> Path:
        return stereo_log(root / f"{name}.mcap", **kw)

    def a_map(name: str) -> Path:
        m = root / name
        shutil.copytree(base, m, symlinks=True)
        return m

    m_out = root / "never-written"  # no case may create it
    ok = log("ok")

    # logs: memory, limits, tracebacks
    p = log("png-bomb", image=png_bomb, image_type=COMPRESSED_IMAGE)
    case("png-bomb-info", ["info", p], "png-bomb.mcap")
    case("png-bomb-teach", ["teach", p, "--map", m_out], "png-bomb.mcap")
    p = log("jpeg-60000", image=jpeg_claiming(60000, 60000), image_type=COMPRESSED_IMAGE)
    case("jpeg-huge-header", ["info", p], "jpeg-60000.mcap")
    p = log("raw-huge", image=raw_claiming(20000, 20000))
    case("raw-image-20000x20000", ["info", p], "raw-huge.mcap")
    p = log("raw-wide", image=raw_claiming(100000, 1, "mono8"))
    case("raw-image-100000-wide", ["teach", p, "--map", m_out], "raw-wide.mcap")
    p = log("coeffs-3m", info=lambda side: {"d": [0.0] * 3_000_000}, n=1)
    case("camera-info-3m-coefficients", ["info", p], "coeffs-3m.mcap")
    p = log("coeffs-3", info=lambda side: {"d": [0.0] * 3})
    case("camera-info-3-coefficients-info", ["info", p], "coeffs-3.mcap")
    case("camera-info-3-coefficients-teach", ["teach", p, "--map", m_out], "coeffs-3.mcap")
    p = log("info-0x0", info=lambda side: {"width": 0, "height": 0})
    case("camera-info-0x0", ["teach", p, "--map", m_out], "info-0x0.mcap")
    p = log("info-nan", info=lambda side: {"k": [float("nan")] * 9})
    case("camera-info-nan-K", ["info", p], "info-nan.mcap")
    p = log("no-header", image=image_without_header, image_msgdef=NO_HEADER_IMAGE)
    case("image-without-header", ["info", p], "no-header.mcap")
    p = log("tiff", image=float_tiff, image_type=COMPRESSED_IMAGE)
    case("float-tiff", ["info", p], "tiff.mcap")
    p = log("far-clock", right_offset_ns=3_600 * 10**9, n=80)
    case("right-clock-an-hour-ahead", ["info", p], "far-clock.mcap")
    p = log("odom-zero-q", extra=odometry((0.0, 0.0, 0.0, 0.0)))
    case("odometry-zero-quaternion", ["teach", p, "--map", m_out, "--odometry", "/odom"],
         "odom-zero-q.mcap")
    p = log("tf-zero-q", extra=tf_static((0.0, 0.0, 0.0, 0.0)))
    case("tf-static-zero-quaternion", ["teach", p, "--map", m_out], "tf-zero-q.mcap")
    p = log("odom-nan", extra=odometry((0.0, 0.0, float("nan"), 1.0)))
    case("odometry-nan-quaternion", ["teach", p, "--map", m_out, "--odometry", "/odom"],
         "odom-nan.mcap")
    def bag_folder(name: str, meta: dict | str, files: dict) -> Path:
        d = root / name
        d.mkdir()
        for fname, content in files.items():
            (d / fname).write_bytes(content)
        (d / "metadata.yaml").write_text(meta if isinstance(meta, str) else yaml.safe_dump(
            {"rosbag2_bagfile_information": {"storage_identifier": "mcap", **meta}}))
        return d

    laughs = ["x:", "  a0: &a0 [" + ",".join(['"lol"'] * 10) + "]"]
    laughs += [f"  a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    laughs += ["rosbag2_bagfile_information:", "  relative_file_paths: *a8", ""]
    p = bag_folder("yaml-bomb", "\n".join(laughs), {"a.mcap": ok.read_bytes()})
    case("metadata-yaml-billion-laughs", ["info", p], "yaml-bomb/metadata.yaml")
    p = bag_folder("listed-twice", {"relative_file_paths": ["a.mcap", "./a.mcap", "a.mcap"]},
                   {"a.mcap": ok.read_bytes()})
    case("split-bag-file-listed-twice", ["info", p], "listed-twice/metadata.yaml")
    p = bag_folder("copied-parts", {"relative_file_paths": ["a.mcap", "b.mcap"]},
                   {"a.mcap": ok.read_bytes(), "b.mcap": ok.read_bytes()})
    case("split-bag-parts-copies", ["info", p], "copied-parts/b.mcap")
    zeros = zstandard.ZstdCompressor().compress(ok.read_bytes() + bytes(200 * 2**20))
    p = bag_folder("zstd-bomb", {"relative_file_paths": ["z.mcap.zstd"],
                                 "compression_mode": "FILE", "compression_format": "zstd"},
                   {"z.mcap.zstd": zeros})
    case("file-compressed-part-of-200-mb", ["info", p], "z.mcap.zstd")
    # review 2: each part passes its own bound (64 MiB at least), all are decompressed at once
    part = zstandard.ZstdCompressor().compress(ok.read_bytes() + bytes(40 * 2**20))
    p = bag_folder("tiny-parts", {"relative_file_paths": ["a.mcap.zstd", "b.mcap.zstd",
                                                          "c.mcap.zstd"],
                                  "compression_mode": "FILE", "compression_format": "zstd"},
                   {"a.mcap.zstd": part, "b.mcap.zstd": part, "c.mcap.zstd": part})
    case("file-compressed-parts-of-40-mb-together", ["info", p], "tiny-parts together")
    p = bag_folder("files-a-number", {"relative_file_paths": ["z.mcap.zstd"], "files": 5,
                                      "compression_mode": "file", "compression_format": "zstd"},
                   {"z.mcap.zstd": zstandard.ZstdCompressor().compress(ok.read_bytes())})
    case("file-compressed-files-entry-a-number", ["info", p], "files-a-number")
    p = bag_folder("one-part", {"relative_file_paths": ["a.mcap"]}, {"a.mcap": ok.read_bytes()})
    case("convert-log-force-over-its-metadata-yaml",
         ["convert", "log", p, "--out", p / "metadata.yaml", "--force"], "one-part")
    data = ok.read_bytes()
    (root / "cut.mcap").write_bytes(data[: len(data) // 2])
    case("truncated", ["teach", root / "cut.mcap", "--map", m_out], "cut.mcap")
    (root / "empty.mcap").write_bytes(b"")
    case("empty-file", ["info", root / "empty.mcap"], "empty.mcap")
    (root / "text.mcap").write_text("not a bag at all")
    case("not-mcap", ["info", root / "text.mcap"], "text.mcap")
    (root / "magic-only.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(3000))
    case("magic-then-noise", ["info", root / "magic-only.mcap"], "magic-only.mcap")
    unc = log("uncompressed", compression=CompressionType.NONE)
    p = flip_in_chunk(unc, root / "flipped.mcap")
    case("flipped-bit-in-chunk", ["info", p], "flipped.mcap")
    case("flipped-bit-in-chunk-teach", ["teach", p, "--map", m_out], "flipped.mcap")
    b = bytearray(unc.read_bytes())
    at = 8  # after the magic: walk the records (opcode, u64 length) to the first chunk
    while b[at] != 0x06:
        at += 9 + struct.unpack("<Q", b[at + 1:at + 9])[0]
    b[at + 1:at + 9] = struct.pack("<Q", 2**62)  # its length: 4 EiB
    (root / "huge-record.mcap").write_bytes(bytes(b[:-2000]))  # and no index to go around it
    case("record-length-4-eib", ["info", root / "huge-record.mcap"], "huge-record.mcap")

    def garbage_schema(w):
        s = w.register_schema(IMAGE, "ros2msg", b"uint32 height\nnotatype[ width\n")
        for side in ("left", "right"):
            c = w.register_channel(f"/stereo/{side}/image_raw", "cdr", s)
            w.add_message(c, 1, b"\0" * 16, 1)
    p = raw_mcap(root / "bad-schema.mcap", garbage_schema)
    case("damaged-message-definition", ["info", p], "bad-schema.mcap")

    def json_images(w):
        s = w.register_schema(IMAGE, "jsonschema", b"{}")
        for side in ("left", "right"):
            c = w.register_channel(f"/stereo/{side}/image_raw", "json", s)
            w.add_message(c, 1, b'{"height": 1}', 1)
    p = raw_mcap(root / "json-images.mcap", json_images)
    case("json-encoded-images", ["info", p], "json-images.mcap")
    case("left-topic-missing", ["info", ok, "--left", "/nope", "--right",
                                "/stereo/right/image_raw"], "/nope")
    case("left-is-camera-info", ["info", ok, "--left", "/stereo/left/camera_info", "--right",
                                 "/stereo/right/image_raw"], "not an image topic")
    mono = root / "mono.mcap"

    def mono_only(w):
        s = w.register_schema(IMAGE, "ros2msg", MSGDEFS[IMAGE].encode())
        c = w.register_channel("/cam/image_raw", "cdr", s)
        w.add_message(c, 1, b"\0" * 8, 1)
    raw_mcap(mono, mono_only)
    case("no-stereo-pair", ["info", mono], "mono.mcap")

    # calibration files
    cl = ros_camera_yaml(root / "left-640px.yaml", width="640px")
    right_p = "[50, 0, 20, -6, 0, 50, 15, 0, 0, 0, 1, 0]"
    cr = ros_camera_yaml(root / "right.yaml", p=right_p)
    case("camera-yaml-640px", ["info", ok, "--calib", cl, "--calib", cr], "left-640px.yaml")
    c3 = ros_camera_yaml(root / "left-d3.yaml", d="[0.1, 0.0, 0.0]")
    case("camera-yaml-3-coefficients", ["teach", ok, "--map", m_out, "--calib", c3, "--calib",
                                        ros_camera_yaml(root / "right-d3.yaml", p=right_p,
                                                        d="[0.1, 0.0, 0.0]")], "left-d3.yaml")
    cp = ros_camera_yaml(root / "left-p-short.yaml", p="[50, 0, 20]")
    case("camera-yaml-short-P", ["info", ok, "--calib", cp, "--calib", cr], "left-p-short.yaml")
    # issue 16: intrinsics no camera has (fx 1e300 ended in a ZeroDivisionError)
    fe = {"d": "[0, 0, 0, 0]", "model": "kannala_brandt"}
    fe_r = ros_camera_yaml(root / "fisheye-right.yaml", p=right_p, **fe)
    for cid, k, p in (("fisheye-fx-1e300", "[1.0e+300, 0, 20, 0, 50, 15, 0, 0, 1]", None),
                      ("fisheye-fx-zero", "[0, 0, 20, 0, 50, 15, 0, 0, 1]", None),
                      ("fisheye-principal-point-outside", "[50, 0, 900, 0, 50, 15, 0, 0, 1]",
                       None),
                      ("fisheye-P-fy-1e300", None, "[50, 0, 20, 0, 0, 1e300, 15, 0, 0, 0, 1, 0]")):
        f = ros_camera_yaml(root / f"{cid}.yaml", **fe, **({"k": k} if k else {}),
                            **({"p": p} if p else {}))
        case(f"camera-yaml-{cid}", ["info", ok, "--calib", f, "--calib", fe_r], f"{cid}.yaml")
    f = ros_camera_yaml(root / "pinhole-fx-tiny.yaml", k="[1e-3, 0, 20, 0, 1e-3, 15, 0, 0, 1]")
    case("camera-yaml-pinhole-fx-tiny", ["info", ok, "--calib", f, "--calib", cr],
         "pinhole-fx-tiny.yaml")
    (root / "notyaml.yaml").write_text("image_width: [unclosed\n")
    case("camera-yaml-not-yaml", ["info", ok, "--calib", root / "notyaml.yaml", "--calib", cr],
         "notyaml.yaml")
    (root / "calib11.txt").write_text("P0: 1 2 3 4 5 6 7 8 9 10 11\nP1: 1 2 3\n")
    case("kitti-calib-11-numbers", ["info", ok, "--calib", root / "calib11.txt"], "calib11.txt")
    (root / "calib-nan.txt").write_text("P0: nan 0 20 0 0 50 15 0 0 0 1 0\n"
                                        "P1: nan 0 20 -6 0 50 15 0 0 0 1 0\n")
    case("kitti-calib-nan", ["info", ok, "--calib", root / "calib-nan.txt"], "calib-nan.txt")
    e0 = root / "sensor-left.yaml"
    e0.write_text(_sensor_yaml())
    e1 = root / "sensor-singular.yaml"
    e1.write_text(_sensor_yaml([0.0] * 16))
    case("euroc-calib-singular-T_BS", ["info", ok, "--calib", e0, "--calib", e1],
         "sensor-singular.yaml")

    # dataset folders
    def convert(cid, kind, src, names):
        case(cid, ["convert", kind, src, "--out", root / f"out-{cid}/"], names)

    convert("kitti-times-short", "kitti", kitti(root / "k-times-short", times="0.0\n0.1\n"),
            "times.txt")
    convert("kitti-times-nan", "kitti", kitti(root / "k-times-nan", times="0\n0.1\nnan\n0.3\n"),
            "times.txt")
    convert("kitti-times-1e10", "kitti", kitti(root / "k-times-big",
                                              times="0\n0.1\n1e10\n1e10\n"), "times.txt")
    convert("kitti-times-backwards", "kitti", kitti(root / "k-times-back",
                                                   times="0\n0.3\n0.2\n0.4\n"), "times.txt")
    convert("kitti-times-text", "kitti", kitti(root / "k-times-text", times="a b c d\n"),
            "times.txt")
    convert("kitti-poses-11-columns", "kitti",
            kitti(root / "k-poses-11", poses="1 0 0 0 0 1 0 0 0 0 1\n" * 4), "poses.txt")
    convert("kitti-poses-not-rotations", "kitti",
            kitti(root / "k-poses-rot", poses="2 0 0 0 0 2 0 0 0 0 2 0\n" * 4), "poses.txt")
    convert("kitti-no-calib", "kitti", kitti(root / "k-no-calib", calib="nothing here\n"),
            "calib.txt")
    k = kitti(root / "k-broken-png")
    (k / "image_0" / "000000.png").write_bytes(b"\x89PNG broken")
    convert("kitti-broken-first-png", "kitti", k, "000000.png")
    k = kitti(root / "k-broken-later-png")  # found while writing: the --out DIR/ goes again
    (k / "image_1" / "000002.png").write_bytes(b"\x89PNG broken")
    convert("kitti-broken-third-png", "kitti", k, "000002.png")
    k = kitti(root / "k-frames-differ")
    (k / "image_1" / "000003.png").unlink()
    convert("kitti-frames-differ", "kitti", k, "k-frames-differ")
    k = kitti(root / "k-png-too-wide")  # issue 16: a header over the limit, before decoding
    cv2.imwrite(str(k / "image_1" / "000002.png"), np.zeros((1, 17000), np.uint8))
    convert("kitti-png-wider-than-limit", "kitti", k, "000002.png")
    k = kitti(root / "k-png-bomb")
    (k / "image_0" / "000001.png").write_bytes(png_bomb(None, "left", 0)["data"])
    convert("kitti-png-bomb", "kitti", k, "000001.png")
    k = kitti(root / "k-fifo")  # a FIFO would block the conversion forever
    (k / "image_0" / "000002.png").unlink()
    os.mkfifo(k / "image_0" / "000002.png")
    convert("kitti-image-fifo", "kitti", k, "000002.png")
    k = kitti(root / "k-link-outside")
    cv2.imwrite(str(outside / "photo.png"), np.zeros((H, W), np.uint8))
    (k / "image_1" / "000001.png").unlink()
    (k / "image_1" / "000001.png").symlink_to(outside / "photo.png")
    convert("kitti-image-link-outside", "kitti", k, "000001.png")
    convert("euroc-path-escape", "euroc", euroc(root / "e-escape", rows=[
        "1403636579763555584,../../../../outside/victim.txt"]), "row 2")
    convert("euroc-absolute-path", "euroc", euroc(root / "e-absolute", rows=[
        f"1403636579763555584,{outside / 'victim.txt'}"]), "row 2")
    e = euroc(root / "e-link")
    lnk = e / "mav0" / "cam1" / "data" / "1403636579763555584.png"
    lnk.unlink()
    lnk.symlink_to(outside / "victim.txt")
    convert("euroc-image-link-outside", "euroc", e, "row 2")
    convert("euroc-timestamp-negative", "euroc", euroc(root / "e-neg", rows=[
        "-5,1403636579763555584.png"]), "row 2")
    convert("euroc-data-csv-garbage", "euroc", euroc(root / "e-garbage", rows=["abc"]),
            "data.csv")
    convert("euroc-singular-T_BS", "euroc", euroc(root / "e-singular", T_BS1=np.zeros((4, 4))),
            "sensor.yaml")
    convert("euroc-T_BS-not-a-rotation", "euroc",
            euroc(root / "e-scaled", T_BS1=np.diag([2.0, 2.0, 2.0, 1.0])), "sensor.yaml")
    convert("euroc-no-intrinsics", "euroc",
            euroc(root / "e-no-intr", sensor1=_sensor_yaml(intrinsics="none")), "sensor.yaml")
    convert("euroc-truth-5-columns", "euroc",
            euroc(root / "e-truth5", truth="1403636579763555584,0,0,0,1\n" * 3), "data.csv")
    convert("euroc-truth-zero-quaternion", "euroc",
            euroc(root / "e-truth-q0", truth="1403636579763555584,0,0,0,0,0,0,0\n"), "data.csv")
    case("convert-out-exists", ["convert", "kitti", kitti(root / "k-ok"), "--out", ok], "ok.mcap")

    # maps and trials, well-formed JSON of wrong types, links, and the folders around them
    def map_case(cid, edit, args, names):
        m = a_map(f"map-{cid}")
        edit(m)
        case(cid, [a if a != "MAP" else m for a in args], names)

    rep2 = ["repeat", "--sim", scen, "--map", "MAP", "--trial", 3]
    rep_force = ["repeat", "--sim", scen, "--map", "MAP", "--trial", 1, "--force"]
    export = ["export", "path", "--map", "MAP", "--format", "tum", "--out", root / "x.tum"]
    report = ["report", "--map", "MAP", "--out", root / "never-report"]
    map_case("map-length-string", lambda m: edit_json(m / "map.json", length_m="x"), rep2,
             "map.json")
    map_case("map-source-list", lambda m: edit_json(m / "map.json", source=[1]), export,
             "map.json")
    map_case("map-num-vertices-string", lambda m: edit_json(m / "map.json", num_vertices="43"),
             report, "map.json")
    map_case("map-spacing-negative", lambda m: edit_json(m / "map.json", vertex_spacing_m=-1),
             rep2, "map.json")
    map_case("map-camera-3-element-extrinsic", lambda m: edit_json(
        m / "map.json", camera={"calibration": {"width": 40, "height": 30, "fx_px": 50.0,
                                                "fy_px": 50.0, "cx_px": 20.0, "cy_px": 15.0,
                                                "baseline_m": 0.12},
                                "T_base_camera": [1, 2, 3]}), export, "T_base_camera")
    map_case("map-version-99", lambda m: edit_json(m / "map.json", version=99), rep2,
             "map.json")
    map_case("map-json-a-list", lambda m: (m / "map.json").write_text("[1, 2]"), rep2,
             "map.json")
    map_case("summary-speed-string",
             lambda m: edit_json(m / "trials" / "0002" / "summary.json", speed_mps="fast"),
             rep2, "summary.json")
    map_case("summary-trial-float",
             lambda m: edit_json(m / "trials" / "0001" / "summary.json", trial=1.5), report,
             "summary.json")
    map_case("memory-params-list",
             lambda m: edit_table_header(m / "trials" / "0002" / "memory.csv", params=[1]),
             rep2, "memory.csv")
    map_case("memory-law-number",
             lambda m: edit_table_header(m / "trials" / "0002" / "memory.csv", law=7), rep2,
             "memory.csv")

    def vertex_cell(col: int, value: str):
        """Set the first vertex's column ``col`` to ``value``; drop the checksum (allowed)."""
        def edit(m):
            f = m / "vertices.csv"
            lines = f.read_text().splitlines()
            head = json.loads(lines[0][2:])
            head.pop("sha256", None)
            cols = lines[2].split(",")
            cols[col] = value
            lines[0], lines[2] = "# " + json.dumps(head), ",".join(cols)
            f.write_text("\n".join(lines) + "\n")
        return edit
    map_case("vertices-nan", vertex_cell(3, "nan"), rep2, "vertices.csv")
    for cmd in (rep2, export, report):  # issue 16: was an OverflowError in to_numpy(np.int64)
        map_case(f"vertex-id-beyond-int64-{cmd[0]}", vertex_cell(0, "99999999999999999999"), cmd,
                 "vertex_id")

    def lock_link(m):
        (m / ".lock").unlink(missing_ok=True)  # what vtr before issue 16 left in every map
        (m / ".lock").symlink_to(outside / "victim.txt")
    map_case("lock-file-link-inside", lock_link, rep2, ".lock")

    def beside_lock_link(m):
        (m.parent / f".{m.name}.lock").symlink_to(outside / "victim.txt")
    map_case("lock-file-link-beside", beside_lock_link, rep2, ".lock")

    def trials_link(m):
        shutil.rmtree(m / "trials")
        (m / "trials").symlink_to(outside / "folder")
    map_case("trials-link-outside", trials_link, rep_force, "trials")

    def map_json_link(m):
        (outside / "map.json").write_bytes((m / "map.json").read_bytes())
        (m / "map.json").unlink()
        (m / "map.json").symlink_to(outside / "map.json")
    map_case("map-json-link-outside", map_json_link, rep2, "map.json")

    def trial_dir_link(m):
        shutil.copytree(m / "trials" / "0002", outside / "0002")
        shutil.rmtree(m / "trials" / "0002")
        (m / "trials" / "0002").symlink_to(outside / "0002")
    map_case("trial-folder-link-outside", trial_dir_link, rep_force, "0002")
    # issue 16: no output lands inside a map (it would be read as part of it, or merged in)
    for cid, args, names in (
            ("export-trial-into-the-map", ["export", "trial", "--map", "MAP", "--trial", 1,
                                           "--out", "MAP/x.mcap"], "x.mcap"),
            ("export-trial-onto-the-map-folder", ["export", "trial", "--map", "MAP", "--trial",
                                                  1, "--out", "MAP/", "--force"], "--out"),
            ("export-trial-into-a-trial-folder", ["export", "trial", "--map", "MAP", "--trial",
                                                  1, "--out", "MAP/trials/0001/", "--force"],
             "0001"),
            ("export-path-into-the-map", ["export", "path", "--map", "MAP", "--format", "tum",
                                          "--out", "MAP/path.tum"], "path.tum"),
            ("report-into-the-map", ["report", "--map", "MAP", "--out", "MAP", "--force"],
             "--out"),
            ("convert-into-a-map", ["convert", "kitti", kitti(root / "k-into-map"), "--out",
                                    "MAP/", "--force"], "--out")):
        m = a_map(f"map-{cid}")
        case(cid, [str(a).replace("MAP", str(m)) for a in args], names)
    map_case("trial-gap", lambda m: None, ["repeat", "--sim", scen, "--map", "MAP", "--trial",
                                            5], "needs trial 4")
    map_case("trial-exists", lambda m: None, ["repeat", "--sim", scen, "--map", "MAP",
                                               "--trial", 2], "exists")
    # the tidy round (the review's left-alone findings): trials, summaries, export, report
    map_case("trial-folder-copied-under-another-number",
             lambda m: shutil.copytree(m / "trials" / "0001", m / "trials" / "0003"),
             ["repeat", "--sim", scen, "--map", "MAP", "--trial", 4], "0003")
    map_case("trial-folder-missing-below",
             lambda m: shutil.rmtree(m / "trials" / "0001"), rep2, "trial 1 is missing")
    map_case("summary-seed-string",  # a field no command reads
             lambda m: edit_json(m / "trials" / "0001" / "summary.json", seed="7"), report,
             "'seed'")
    map_case("summary-gain-string",
             lambda m: edit_json(m / "trials" / "0002" / "summary.json",
                                 **{"ilc_params.gamma_u": "x"}), report, "ilc_params.gamma_u")
    map_case("summary-causes-number",
             lambda m: edit_json(m / "trials" / "0002" / "summary.json", degraded_causes=5),
             ["export", "trial", "--map", "MAP", "--trial", 2, "--out", root / "never.mcap"],
             "degraded_causes")
    map_case("summary-record-another-log",
             lambda m: edit_json(m / "trials" / "0001" / "summary.json", record=str(ok),
                                 record_size_bytes=1, record_mtime_ns=0),
             ["export", "trial", "--map", "MAP", "--trial", 1, "--out", root / "never.mcap"],
             "ok.mcap: not the log trial 1 recorded")
    map_case("summary-record-mtime-beyond-any-date",  # review: was an OverflowError in _utc
             lambda m: edit_json(m / "trials" / "0001" / "summary.json", record=str(ok),
                                 record_size_bytes=ok.stat().st_size, record_mtime_ns=10**30),
             ["export", "trial", "--map", "MAP", "--trial", 1, "--out", root / "never.mcap"],
             "ok.mcap: not the log trial 1 recorded")
    map_case("trial-folder-of-another-spelling",
             lambda m: shutil.copytree(m / "trials" / "0001", m / "trials" / "1"), report,
             "trials/1")

    def steps_vertex_beyond_the_map(m):  # the checksums made anew, as a crafter would
        from tests.helpers.store import edit_steps
        from vtr_cli.store.mapstore import load_map

        edit_steps(load_map(m), 2, "vertex", "1000000")
    for cmd in (report, ["export", "trial", "--map", "MAP", "--trial", 2, "--out",
                         root / "never.mcap"]):
        map_case(f"steps-vertex-beyond-the-map-{cmd[0]}", steps_vertex_beyond_the_map, cmd,
                 "vertex 1000000")
    map_case("export-trial-over-its-own-log",
             lambda m: edit_json(m / "trials" / "0001" / "summary.json", record=str(ok)),
             ["export", "trial", "--map", "MAP", "--trial", 1, "--out", ok, "--force"],
             "is the log of trial 1")
    # the review of issue 15: a map's experiences/ crafted (a JSON index is parsed whole)
    def index_of_empty_objects(m):  # 21 MB of "{}," parsed whole was 7 million dicts, 1.5 GB
        (m / "experiences").mkdir()
        doc = json.loads((m / "map.json").read_text())
        head = json.dumps({"format": "vtr-experiences", "version": 1, "map_id": doc["map_id"],
                           "block_size": 64, "next_id": 0})[:-1]
        (m / "experiences" / "index.json").write_text(
            head + ', "experiences": [' + ",".join(["{}"] * (7 << 20)) + "]}")
    map_case("experiences-index-of-7-million-objects", index_of_empty_objects,
             ["info", "--map", "MAP"], "index.json: larger than")
    m = root / "map-experiences-block-deflated"  # issue 29: 1 MB within every bound: 1.27 GB
    shutil.copytree(sim_teach / "map", m)
    deflated_experiences(m)
    case("experiences-block-of-1-gb-deflated-to-1-mb",
         ["repeat", sim_teach / "teach.mcap", "--map", m, "--trial", 1],
         "block_000000.npz: format is stored compressed")
    notmap = root / "not-a-map"
    notmap.mkdir()
    (notmap / "notes.txt").write_text("mine")
    case("report-force-over-a-folder-of-other-files",
         ["report", "--map", base, "--out", notmap, "--force"], "notes.txt")
    case("report-force-over-a-file",
         ["report", "--map", base, "--out", outside / "victim.txt", "--force"], "victim.txt")
    case("split-bag-three-parts-at-once",
         ["info", write_ros1_parts(root / "overlap", [(0, 10), (1, 11), (2, 12)])], "overlap")
    case("repeat-on-a-folder-not-a-map", ["repeat", "--sim", scen, "--map", notmap, "--trial",
                                          1], "not-a-map")
    case("teach-into-a-folder-not-a-map", ["teach", "--sim", scen, "--map", notmap],
         "not-a-map")
    case("teach-over-a-map-without-force", ["teach", "--sim", scen, "--map", base], "basemap")
    (root / "map-link").symlink_to(base)
    case("teach-force-onto-a-link", ["teach", "--sim", scen, "--map", root / "map-link",
                                     "--force"], "map-link")

    # option values: usage errors (exit 2) before any work
    rep = ["repeat", "--sim", scen, "--map", base, "--trial", 3]
    for opt, value in (("--wait", "nan"), ("--wait", "inf"), ("--start-speed", "nan"),
                       ("--speed-step", "inf"), ("--max-lateral-error", "nan"),
                       ("--max-speed", "-inf"), ("--speed", "nan"), ("--baseline", "nan")):
        extra = ["--speed", "auto"] if opt in ("--start-speed", "--speed-step",
                                               "--max-lateral-error", "--max-speed") else []
        case(f"option{opt}-{value}", [*rep, *extra, opt, value], opt)
    case("option--baseline-inf-info", ["info", ok, "--baseline", "inf"], "--baseline")
    case("option--rate-nan", ["sim", "record", scen, "--out", root / "never.mcap", "--rate",
                              "nan"], "--rate")
    case("option--extrinsic-zero-quaternion", ["teach", ok, "--map", m_out, "--extrinsic",
                                               *"0 0 0 0 0 0 0".split()], "--extrinsic")
    case("option--extrinsic-1e308", ["teach", ok, "--map", m_out, "--extrinsic",
                                     *"1e308 0 0 0 0 0 1".split()], "--extrinsic")
    case("option--extrinsic-101-m", ["teach", ok, "--map", m_out, "--extrinsic",
                                     *"0 -101 0 0 0 0 1".split()], "--extrinsic")
    case("option--extrinsic-nan", ["teach", ok, "--map", m_out, "--extrinsic",
                                   *"0 0 nan 0 0 0 1".split()], "--extrinsic")
    # issue 29: regular files only (a FIFO in a file's place blocked for ever, repeat while
    # holding the map's lock), nothing followed out, outputs refused inside a map through links
    def fifo(path: Path) -> None:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
        os.mkfifo(path)

    trial2 = ["export", "trial", "--map", "MAP", "--trial", 2, "--out", root / "never.mcap"]
    for cid, rel, args in (("vertices-csv", "vertices.csv", rep2),
                           ("map-json", "map.json", rep2),
                           ("steps-csv", "trials/0002/steps.csv", trial2),
                           ("memory-csv", "trials/0002/memory.csv", rep2),
                           ("steps-csv-report", "trials/0002/steps.csv", report),
                           ("summary-json", "trials/0002/summary.json", trial2),
                           ("tuning-json", "tuning.json", rep2)):
        map_case(f"fifo-{cid}", lambda m, rel=rel: fifo(m / rel), args, Path(rel).name)
    f = root / "fifo-calib.yaml"
    os.mkfifo(f)
    case("fifo-calib", ["info", ok, "--calib", f], "fifo-calib.yaml")
    f = root / "fifo-calib.txt"
    os.mkfifo(f)
    case("fifo-calib-kitti", ["info", ok, "--calib", f], "fifo-calib.txt")
    f = root / "fifo-params.toml"
    os.mkfifo(f)
    case("fifo-params", ["repeat", ok, "--map", base, "--trial", 3, "--params", f],
         "fifo-params.toml")
    f = root / "fifo-scenario.toml"
    os.mkfifo(f)
    case("fifo-scenario", ["sim", "record", f, "--out", root / "never.mcap"],
         "fifo-scenario.toml")
    for cid, rel in (("sensor-yaml", "mav0/cam1/sensor.yaml"), ("data-csv", "mav0/cam0/data.csv"),
                     ("ground-truth", "mav0/state_groundtruth_estimate0/data.csv")):
        e = euroc(root / f"e-fifo-{cid}", truth="1403636579763555584,0,0,0,1,0,0,0\n")
        fifo(e / rel)
        convert(f"euroc-fifo-{cid}", "euroc", e, Path(rel).name)
    e = euroc(root / "e-truth-link", truth="1403636579763555584,0,0,0,1,0,0,0\n")
    gt = e / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    shutil.copy(gt, outside / "truth.csv")
    gt.unlink()
    gt.symlink_to(outside / "truth.csv")
    convert("euroc-ground-truth-link-outside", "euroc", e, "a link out of")
    for name in ("calib.txt", "times.txt", "poses.txt"):
        k = kitti(root / f"k-fifo-{name[:-4]}", times="0\n0.1\n0.2\n0.3\n")
        fifo(k / name)
        convert(f"kitti-fifo-{name[:-4]}", "kitti", k, name)

    def trials_link_beside(m):  # report --out tlink/0002 wrote a trial folder into the map
        (m.parent / f"tlink-{m.name}").symlink_to(m / "trials")
    for cid, out, extra in (("report", "0003", []), ("export-path", "x.tum",
                                                     ["--format", "tum"])):
        m = a_map(f"map-out-through-link-{cid}")
        trials_link_beside(m)
        cmd = ["report"] if cid == "report" else ["export", "path"]
        case(f"{cid}-out-through-a-link-into-the-map",
             [*cmd, "--map", m, *extra, "--out", m.parent / f"tlink-{m.name}" / out],
             "inside the vtr map")
    # issue 29: tracebacks on values within the types but beyond what the code can take
    from tests.helpers.kitti import mat, write_drive
    from tests.helpers.store import edit_steps
    from vtr_cli.store.mapstore import load_map

    ilc_check = ["ilc", "check", "--map", "MAP"]
    for cid, key, value in (("rate-0", "control_rate_hz", 0), ("rate-1e6", "control_rate_hz", 1e6),
                            ("delay-1e9", "delay_s", 1e9)):  # ZeroDivisionError, hang, MemoryError
        map_case(f"ilc-check-plant-{cid}", lambda m, key=key, value=value: edit_json(
            m / "trials" / "0002" / "summary.json", **{f"plant_model.{key}": value}),
            ilc_check, f"plant_model.{key}")
    map_case("report-summary-figure-1.7e308", lambda m: edit_json(
        m / "trials" / "0002" / "summary.json", max_lateral_error_m=1.7e308), report,
        "max_lateral_error_m")  # an OverflowError in the figures
    map_case("report-step-figure-1.7e308", lambda m: edit_steps(
        load_map(m), 2, "lateral_error_m", "1.7e308"), report, "lateral_error_m")
    map_case("export-path-nan-step-time", lambda m: edit_steps(load_map(m), 2, "time_s", ""),
             ["export", "path", "--map", "MAP", "--trial", 2, "--format", "tum", "--out",
              root / "never.tum"], "time_s nan")  # was written as -9223372037.1
    map_case("export-trial-step-time-beyond-a-log", lambda m: edit_steps(
        load_map(m), 2, "time_s", "3e9"), trial2, "time_s 3e+09")  # struct.error
    map_case("export-map-vertex-stamp-beyond-a-log",
             vertex_cell(1, str(2**62)), ["export", "map", "--map", "MAP", "--out",
                                          root / "never-map.mcap"], "stamp_ns")  # struct.error
    for cid, R in (("zero", np.zeros((3, 3))), ("2I", 2 * np.eye(3))):
        d = write_drive(root / f"kraw-rect-{cid}")
        f = d.parent / "calib_cam_to_cam.txt"
        f.write_text(f.read_text().replace(f"R_rect_00: {mat(np.eye(3))}", f"R_rect_00: {mat(R)}"))
        convert(f"kitti-raw-R_rect_00-{cid}", "kitti", d, "R_rect_00")
    # issue 29: values each within their bounds that together ask for more than the machine
    # holds (GB of texture, steps or band), refused before any work naming the key
    for cid, text, names in (
            ("ground-res-0.005", SMALL_SCENARIO + "[world]\nground_res_m = 0.005\n",
             "ground_res_m = 0.005"),
            ("route-2-km", SMALL_SCENARIO.replace("[[3.0, 0.0], [3.0, 0.3], [3.0, 0.0]]",
                                                  "[[2000.0, 0.0]]"), "ground_res_m"),
            ("ground-range-60", SMALL_SCENARIO + "[world]\nground_range_m = 60\n",
             "ground_range_m = 60"),
            ("1000-hz-spacing-1e-4", SMALL_SCENARIO.replace("control_rate_hz = 10",
                                                            "control_rate_hz = 1000")
             + "[teach]\nvertex_spacing_m = 1e-4\n", "vertex_spacing_m = 0.0001"),
            ("1000-hz-at-0.01-mps", SMALL_SCENARIO.replace(
                "control_rate_hz = 10", "control_rate_hz = 1000").replace(
                "speed_mps = 0.5", "speed_mps = 0.01"), "control_rate_hz = 1000")):
        f = root / f"budget-{cid}.toml"
        f.write_text(text)
        case(f"scenario-{cid}-sim-record", ["sim", "record", f, "--out", root / "never.mcap"],
             names)
        case(f"scenario-{cid}-teach", ["teach", "--sim", f, "--map", m_out], names)
    case("repeat-speed-1e-9", [*rep, "--speed", "1e-9"], "--speed = 1e-09")
    from tests.helpers.calib import EUROC_CAMCHAIN  # opposite-facing cameras
    f = root / "camchain-backwards.yaml"
    f.write_text(EUROC_CAMCHAIN.replace(
        "[0.9999972564779, 0.0023129076, 0.0003760869,", "[-1.0, 0.0, 0.0,").replace(
        "[-0.0023168009, 0.9999325452, 0.0113820009,", "[0.0, 1.0, 0.0,").replace(
        "[-0.0003497170, -0.0113828436, 0.9999351500,", "[0.0, 0.0, -1.0,"))
    case("kalibr-cameras-facing-opposite-ways", ["info", ok, "--calib", f], "optical axes")
    return root, cases


def run_corpus(root: Path, cases, tmp_path: Path) -> list[dict]:
    spec = tmp_path / "cases.json"
    spec.write_text(json.dumps([{"id": c, "args": a} for c, a, _ in cases]))
    out = tmp_path / "out"
    out.mkdir()
    cmd = [sys.executable, "-m", "tests.robustness.hostile_runner", str(spec), str(out),
           str(root)] + (["--exec"] if FULL else [])
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=900,
                       cwd=Path(__file__).parents[2], env=os.environ | {"MPLBACKEND": "Agg"})
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_the_hostile_corpus_is_refused_cleanly(corpus, tmp_path):
    root, cases = corpus
    assert len(cases) >= 60  # issue 16
    results = {r["id"]: r for r in run_corpus(root, cases, tmp_path)}
    record_results("hostile corpus", list(results.values()))
    failures = []
    for cid, _args, names in cases:
        r = results[cid]
        lines = [ln for ln in r["stderr"].splitlines() if ln.strip()]
        if r["rc"] == 1:
            errors = [ln for ln in lines if ln.startswith("vtr: error: ")]
            others = [ln for ln in lines if not ln.startswith("vtr: ")]
        elif r["rc"] == 2:
            errors = [ln for ln in lines if ln.startswith("Error: ")]
            others = [ln for ln in lines if not (ln.startswith(("Error: ", "Usage: ", "Try ")))]
        else:
            errors, others = [], lines
        problems = []
        if r["rc"] not in (1, 2):
            problems.append(f"exit {r['rc']}")
        if len(errors) != 1 or others or "Traceback" in r["stderr"]:
            problems.append("not one error line")
        elif names not in errors[0]:
            problems.append(f"does not name {names!r}")
        if r["peak_mb"] >= PEAK_LIMIT_MB:
            problems.append(f"peak {r['peak_mb']:.0f} MB")
        if r["seconds"] > TIMEOUT_S:
            problems.append(f"{r['seconds']:.0f} s")
        if r["changed"]:
            problems.append(f"changed {r['changed']}")
        if problems:
            failures.append(f"{cid}: {'; '.join(problems)}: {r['stderr'][-600:]!r}")
    assert not failures, "\n".join(failures)
    assert (root / "outside" / "victim.txt").read_text() == "precious"
    peak = max(r["peak_mb"] for r in results.values())
    print(f"hostile corpus: {len(cases)} cases, peak {peak:.0f} MB")
