"""The guide's table of limits (docs/guide/errors.md) states the values the code enforces, and
each refusal it quotes is what vtr really prints."""

from __future__ import annotations

import io
import re
import struct
import zlib
from pathlib import Path

import pytest
import zstandard
from click.testing import CliRunner
from mcap_ros2.writer import Writer

from vtr_cli.cli import main
from vtr_cli.datasets.common import MAX_CALIB_BYTES, MAX_TEXT_BYTES, read_text
from vtr_cli.datasets.kitti import _kitti_times
from vtr_cli.errors import LogError
from vtr_cli.logs import bags, base, budget, images, reader, stereo
from vtr_cli.logs.messages import CAMERA_INFO, COMPRESSED_IMAGE, IMAGE, MSGDEFS, header
from vtr_cli.logs.writer import camera_info_fields
from vtr_cli.validation import MAX_STAMP_NS

PAGE = Path(__file__).parents[2] / "docs" / "guide" / "errors.md"


def limits_table() -> dict[str, tuple[str, str]]:
    """limit -> (value, what the refusal says) from the guide's table."""
    text = PAGE.read_text()
    section = text[text.index("## Limits and what each refusal says"):]
    rows = {}
    for line in section.splitlines()[1:]:
        if line.startswith("#"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0] not in ("limit", "---"):
            rows[cells[0]] = (cells[1], cells[2].strip("`"))
    return rows


def test_the_values_are_the_code_s():
    t = limits_table()
    assert t["image pixels"][0] == f"{images.MAX_IMAGE_PIXELS / 1e6:g} megapixels"
    assert t["image side"][0] == f"{images.MAX_IMAGE_SIDE} px"
    assert t["image decoded"][0] == f"{images.MAX_IMAGE_BYTES} bytes"
    assert t["Image / CompressedImage message"][0] == \
        f"{base.MAX_MESSAGE_BYTES[IMAGE]} bytes" == \
        f"{base.MAX_MESSAGE_BYTES[COMPRESSED_IMAGE]} bytes"
    assert t["file of a bag compressed by file"][0] == \
        f"{bags.MAX_FILE_RATIO} times its size, at least {bags.MIN_FILE_LIMIT_BYTES} bytes"
    assert t["files of a bag compressed by file, together"][0] == \
        f"{bags.MAX_FILE_RATIO} times their size, at least {bags.MIN_FILE_LIMIT_BYTES} bytes"
    assert t["CameraInfo message"][0] == f"{base.MAX_MESSAGE_BYTES[CAMERA_INFO]} bytes"
    assert t["any other message"][0] == f"{base.MAX_OTHER_MESSAGE_BYTES} bytes"
    assert t["distortion coefficients"][0] == str(images.MAX_DISTORTION_COEFFS)
    assert t["frames waiting for their stereo partner"][0] == \
        f"{stereo.MAX_PENDING_FRAMES} per camera"
    assert t["reorder window of a log without index"][0] == \
        f"{reader.REORDER_MESSAGES} messages, {reader.REORDER_BYTES} bytes"
    assert t["time stamps"][0] == f"0 to {MAX_STAMP_NS // 10**9} s"
    assert t["split bag parts read at once"][0] == str(bags.MAX_OPEN_PARTS)
    assert t["ROS 1 record header"][0] == f"{budget.MAX_ROS1_HEADER_BYTES} bytes"
    assert t["ROS 1 connections (topics of publishers)"][0] == str(budget.MAX_ROS1_CONNECTIONS)
    assert t["MCAP summary section"][0] == f"{reader.MAX_SUMMARY_BYTES >> 20} MiB"
    assert t["dataset text file (times.txt, poses.txt, timestamps.txt)"][0] == \
        f"{MAX_TEXT_BYTES} bytes"
    assert t["calibration text file, KITTI oxts record"][0] == f"{MAX_CALIB_BYTES} bytes"
    assert len(t) == 19  # every row is checked here


def _matches(says: str, message: str) -> bool:
    """The guide's words, with ``N`` and ``...`` for what varies, occur in ``message``."""
    pattern = re.escape(says).replace(r"\.\.\.", ".*").replace("N", r"\d+")
    return re.search(pattern, message) is not None


def test_the_refusals_are_what_vtr_says(tmp_path):
    t = limits_table()
    with pytest.raises(LogError) as e:
        images.check_image_size(20000, 20000, "f")
    assert _matches(t["image pixels"][1], str(e.value)), e.value
    ihdr = b"IHDR" + struct.pack(">IIBBBBB", 7000, 7000, 16, 6, 0, 0, 0)  # 16-bit RGBA
    png = b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + ihdr + struct.pack(">I", zlib.crc32(ihdr))
    with pytest.raises(LogError) as e:  # 49 MP, under the pixel limit, but 392 MB decoded
        images.decode_compressed("png", png, "f")
    assert _matches(t["image decoded"][1], str(e.value)), e.value

    class Info:
        width, height, k, r, p = 40, 30, [1.0] * 9, [1.0] * 9, [1.0] * 12
        d = [0.0] * 15

    with pytest.raises(LogError) as e:
        stereo.check_camera_info(Info, "f")
    assert _matches(t["distortion coefficients"][1], str(e.value)), e.value

    path = tmp_path / "big-info.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        s = w.register_msgdef(CAMERA_INFO, MSGDEFS[CAMERA_INFO])
        fields = camera_info_fields(40, 30, 50.0, 50.0, 20.0, 15.0) | {"d": [0.0] * 9000}
        w.write_message("/cam/camera_info", s, {"header": header(1, "cam"), **fields},
                        log_time=1)
        w.finish()
    with pytest.raises(LogError) as e:
        list(reader.Log(path).messages(["/cam/camera_info"]))
    assert _matches(t["CameraInfo message"][1], str(e.value)), e.value

    zst = tmp_path / "b.mcap.zstd"  # zeros: zstd shrinks them ~ 30000 times
    zst.write_bytes(zstandard.ZstdCompressor().compress(bytes(bags.MIN_FILE_LIMIT_BYTES + 1)))
    with pytest.raises(LogError) as e:
        bags.check_file_compressed(zst)
    assert _matches(t["file of a bag compressed by file"][1], str(e.value)), e.value
    half = tmp_path / "h.mcap.zstd"  # two parts, each under its own bound, not together
    half.write_bytes(zstandard.ZstdCompressor().compress(bytes(bags.MIN_FILE_LIMIT_BYTES // 2 + 1)))
    (tmp_path / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    with pytest.raises(LogError) as e:
        bags._Scratch().folder(tmp_path / "metadata.yaml", (half, half))
    assert _matches(t["files of a bag compressed by file, together"][1], str(e.value)), e.value

    budget.install()
    from rosbags.rosbag1.reader import Header, RecordType

    with pytest.raises(LogError) as e:
        Header.read(io.BytesIO((budget.MAX_ROS1_HEADER_BYTES + 1).to_bytes(4, "little")))
    assert _matches(t["ROS 1 record header"][1], str(e.value)), e.value
    fields = b"".join(len(f).to_bytes(4, "little") + f for f in (
        b"op=\x03", b"conn_count=" + (budget.MAX_ROS1_CONNECTIONS + 1).to_bytes(4, "little")))
    with pytest.raises(LogError) as e:
        Header.read(io.BytesIO(len(fields).to_bytes(4, "little") + fields), RecordType.BAGHEADER)
    assert _matches(t["ROS 1 connections (topics of publishers)"][1], str(e.value)), e.value
    footer = b"\x02" + (20).to_bytes(8, "little") + (8).to_bytes(8, "little") + bytes(12)
    (tmp_path / "s.mcap").write_bytes(reader.MCAP_MAGIC + bytes(reader.MAX_SUMMARY_BYTES + 1)
                                      + footer + reader.MCAP_MAGIC)
    with pytest.raises(LogError) as e, open(tmp_path / "s.mcap", "rb") as f:
        reader.check_summary_size(tmp_path / "s.mcap", f)
    assert _matches(t["MCAP summary section"][1], str(e.value)), e.value

    (tmp_path / "huge.txt").write_bytes(bytes(MAX_TEXT_BYTES + 1))
    with pytest.raises(LogError) as e:
        _kitti_times(tmp_path / "huge.txt", 2)
    assert _matches(t["dataset text file (times.txt, poses.txt, timestamps.txt)"][1],
                    str(e.value)), e.value
    (tmp_path / "huge.txt").write_bytes(bytes(MAX_CALIB_BYTES + 1))
    with pytest.raises(LogError) as e:
        read_text(tmp_path / "huge.txt", None, "KITTI calibration", MAX_CALIB_BYTES)
    assert _matches(t["calibration text file, KITTI oxts record"][1], str(e.value)), e.value
    (tmp_path / "times.txt").write_text("0\nnan\n")
    with pytest.raises(LogError) as e:
        _kitti_times(tmp_path / "times.txt", 2)
    assert _matches(t["time stamps"][1], str(e.value)), e.value

    (tmp_path / "s.toml").write_text("")
    out = CliRunner().invoke(main, ["repeat", "--sim", str(tmp_path / "s.toml"), "--map",
                                    str(tmp_path / "m"), "--trial", "1", "--wait", "nan"])
    assert out.exit_code == 2
    assert t["option values"][1].split(" (exit")[0].strip("`") in out.output, out.output
