"""Reading logs: an MCAP built by mcap_ros2's own writer (independent of vtr's), rosbag2 folders,
stereo detection and pairing, and every kind of bad input."""

import struct
import tracemalloc

import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer

from tests.helpers.logs import mcap_chunk_listed, write_log
from vtr_cli.errors import CalibrationError, LogError
from vtr_cli.logs.messages import IMAGE, MSGDEFS, POSE_STAMPED, header
from vtr_cli.logs.reader import Log
from vtr_cli.logs.stereo import StereoStream, detect_stereo, resolve_calibration


def test_independent_writer_round_trip(tmp_path):
    log = Log(write_log(tmp_path / "a.mcap"))
    topics = detect_stereo(log)
    assert (topics.left, topics.right) == ("/stereo/left/image_raw", "/stereo/right/image_raw")
    assert topics.left_info == "/stereo/left/camera_info"
    cal = resolve_calibration(log, topics)
    assert cal.baseline_m == pytest.approx(0.12) and cal.fx_px == 50.0
    assert (cal.width, cal.height) == (40, 30) and not cal.needs_rectification
    stream = StereoStream(log, topics, cal)
    frames = list(stream)
    assert len(frames) == 5 and frames[0].left.shape == (30, 40)
    assert stream.stats.unpaired_left == stream.stats.unpaired_right == 0


def test_pairing_by_stamp_counts_unpaired(tmp_path):
    log = Log(write_log(tmp_path / "a.mcap", n=6, drop_right=(2, 4), right_offset_ns=3_000_000))
    stream = StereoStream(log, detect_stereo(log), resolve_calibration(log, detect_stereo(log)))
    frames = list(stream)
    assert len(frames) == 4
    assert stream.stats.unpaired_left == 2 and stream.stats.unpaired_right == 0
    far = Log(write_log(tmp_path / "b.mcap", n=4, right_offset_ns=50_000_000))
    s = StereoStream(far, detect_stereo(far), resolve_calibration(far, detect_stereo(far)))
    assert list(s) == [] and s.stats.unpaired_left == 4 and s.stats.unpaired_right == 4


def test_pairing_queue_is_bounded_when_a_clock_is_far_ahead(tmp_path):
    # issue 16 item 4: with the right camera an hour ahead every left frame waited (307 MB
    # before "never pair"); at most MAX_PENDING_FRAMES wait, the older ones count as unpaired
    from vtr_cli.logs.stereo import MAX_PENDING_FRAMES, PairStats, pair_messages

    size = (250, 200)  # 50 KB frames, 300 of them a camera: 15 MB if every left frame waited
    log = Log(write_log(tmp_path / "a.mcap", n=300, size=size, right_size=size, info=False,
                        right_offset_ns=3600 * 10**9))
    topics = detect_stereo(log)
    stats = PairStats()
    tracemalloc.start()
    try:
        assert list(pair_messages(log, topics, 10_000_000, stats)) == []
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert stats.unpaired_left == stats.unpaired_right == 300
    # the waiting frames (60 x 50 KB = 3 MB) and the messages being read, not the 15 MB
    assert MAX_PENDING_FRAMES * 50_000 < 8e6 and peak < 8e6, peak / 1e6


@pytest.mark.parametrize("left,right", [
    ("/zed/zed_node/left/image_rect_color", "/zed/zed_node/right/image_rect_color"),
    ("/camera/camera/infra1/image_rect_raw", "/camera/camera/infra2/image_rect_raw"),
    ("/cam0/image_raw", "/cam1/image_raw"),
])
def test_common_layouts_are_detected(tmp_path, left, right):
    log = Log(write_log(tmp_path / "a.mcap", left=left, right=right))
    t = detect_stereo(log)
    assert (t.left, t.right) == (left, right)
    assert t.left_info == left.rsplit("/", 1)[0] + "/camera_info"


def test_rosbag2_folder(tmp_path):
    bag = tmp_path / "bag"
    bag.mkdir()
    write_log(bag / "bag_0.mcap")
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  storage_identifier: mcap\n"
        "  relative_file_paths: [bag_0.mcap]\n")
    assert Log(bag).path == bag / "bag_0.mcap"
    (bag / "bag_0.mcap").unlink()
    with pytest.raises(LogError, match="rosbag2 folder without its .mcap"):
        Log(bag)


def test_not_mcap_empty_and_missing(tmp_path):
    (tmp_path / "x.mcap").write_text("hello, not a bag")
    with pytest.raises(LogError, match="not an MCAP file"):
        Log(tmp_path / "x.mcap")
    (tmp_path / "e.mcap").write_bytes(b"")
    with pytest.raises(LogError, match="empty file"):
        Log(tmp_path / "e.mcap")
    with pytest.raises(LogError, match="no such log"):
        Log(tmp_path / "none.mcap")


def _reference_count(path, suffix):
    """Messages on topics ending in ``suffix`` that mcap's own reader streams before the damage."""
    n = 0
    with open(path, "rb") as f:
        try:
            for _s, ch, _m in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += ch.topic.endswith(suffix)
        except EndOfFile:
            pass
    return n


def test_truncated_mcap_says_how_much_was_readable(tmp_path):
    # issue 16 item 4: the error said "after 0 readable messages" whatever had been readable
    data = write_log(tmp_path / "a.mcap", n=40).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    log = Log(cut)
    assert not log.indexed
    topics = detect_stereo(log)  # channels are listed from what is readable
    readable = _reference_count(cut, "image_raw")
    assert 0 < readable < 80  # the cut is inside the 40 frames x 2 images
    frames = 0
    with pytest.raises(LogError, match=rf"truncated or damaged after {readable} readable "
                                       "messages of /stereo/left/image_raw"):
        for _ in StereoStream(log, topics, resolve_calibration(log, topics)):
            frames += 1
    assert frames >= readable // 2 - 1  # the pairs before the cut were all delivered


def test_unindexed_log_is_streamed_not_sorted_whole(tmp_path):
    # issue 16 item 4: the library sorts an unindexed log whole in memory before the first
    # message (168 MB for a 190 MB log); a 40 MB log must be read within the reorder window
    size = (500, 400)  # 200 KB images, 200 of them
    data = write_log(tmp_path / "a.mcap", n=100, size=size, right_size=size, info=False,
                     compression=CompressionType.NONE).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) - 1000])  # no footer, no index
    log = Log(cut)
    assert not log.indexed
    tracemalloc.start()
    try:
        with pytest.raises(LogError, match="truncated"):
            for _ in log.messages(["/stereo/left/image_raw", "/stereo/right/image_raw"]):
                pass
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # the window holds 64 messages of 200 KB (12.8 MB); sorting the 40 MB whole needs > 40 MB
    assert peak < 25e6, peak / 1e6


def test_a_flipped_bit_in_a_chunk_is_an_error_not_a_new_pose(tmp_path):
    # issue 16 item 5: one bit turned x = 2.5 into 5.0 and nothing was skipped
    path = tmp_path / "p.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        s = w.register_msgdef(POSE_STAMPED, MSGDEFS[POSE_STAMPED])
        for k in range(5):
            w.write_message("/pose", s, {"header": header(10**9 + k, "map"), "pose": {
                "position": {"x": 2.5, "y": 0.0, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}, log_time=10**9 + k)
        w.finish()
    data = bytearray(path.read_bytes())
    at = data.index(struct.pack("<d", 2.5))
    data[at + 6] ^= 0x10  # 2.5 -> 5.0
    path.write_bytes(bytes(data))
    assert struct.unpack("<d", data[at:at + 8])[0] == 5.0
    with pytest.raises(LogError, match="CRC does not match"):
        for _ in Log(path).messages(["/pose"]):
            pass


def test_missing_topics_list_what_is_there(tmp_path):
    log = Log(write_log(tmp_path / "a.mcap"))
    with pytest.raises(LogError, match=r"no topic /nope \(--left\); topics there: "
                                       r"/stereo/left/camera_info"):
        detect_stereo(log, "/nope", "/stereo/right/image_raw")
    with pytest.raises(LogError, match="not an image topic"):
        detect_stereo(log, "/stereo/left/camera_info", "/stereo/right/image_raw")
    mono = Log(write_log(tmp_path / "b.mcap", right="/other/image_raw"))
    with pytest.raises(LogError, match="no stereo image pair found; topics there"):
        detect_stereo(mono)


def test_left_right_of_different_sizes(tmp_path):
    log = Log(write_log(tmp_path / "a.mcap", right_size=(32, 30), info=False))
    topics = detect_stereo(log)
    from vtr_cli.model.camera import StereoCalibration

    cal = StereoCalibration(40, 30, 50.0, 50.0, 20.0, 15.0, 0.12, "test")
    with pytest.raises(LogError, match="differ in size"):
        list(StereoStream(log, topics, cal))


@pytest.mark.parametrize("baseline,match", [(0.0, "zero"), (-0.1, "negative"),
                                            (7.0, "implausible")])
def test_bad_baseline_names_topic_and_fix(tmp_path, baseline, match):
    log = Log(write_log(tmp_path / "a.mcap", baseline=baseline))
    topics = detect_stereo(log)
    with pytest.raises(CalibrationError, match=f"/stereo/right/camera_info.*{match}.*--baseline"):
        resolve_calibration(log, topics)
    assert resolve_calibration(log, topics, baseline_m=0.2).baseline_m == 0.2


def _encoded(img, enc):
    """(fields of an Image message) of a gray image in encoding ``enc``, built by hand."""
    import cv2

    h, w = img.shape
    if enc == "mono8":
        return {"encoding": enc, "step": w, "data": img.tobytes()}
    if enc == "mono16":
        return {"encoding": enc, "step": 2 * w, "data": (img.astype("<u2") << 8).tobytes()}
    conv = {"rgb8": cv2.COLOR_GRAY2RGB, "bgr8": cv2.COLOR_GRAY2BGR, "rgba8": cv2.COLOR_GRAY2RGBA,
            "bgra8": cv2.COLOR_GRAY2BGRA}
    if enc in conv:
        c = cv2.cvtColor(img, conv[enc])
        return {"encoding": enc, "step": w * c.shape[2], "data": c.tobytes()}
    return {"encoding": enc, "step": w, "data": img.tobytes()}  # bayer of a gray scene


@pytest.mark.parametrize("enc", ["mono8", "mono16", "rgb8", "bgr8", "rgba8", "bgra8",
                                 "bayer_rggb8", "bayer_grbg8", "jpeg", "png"])
def test_each_encoding_through_an_independent_mcap(tmp_path, enc):
    import cv2

    from vtr_cli.logs.messages import COMPRESSED_IMAGE

    img = np.full((24, 32), 100, np.uint8)
    img[8:16, 8:24] = 200
    with open(tmp_path / "a.mcap", "wb") as f:
        w = Writer(f)
        kind = COMPRESSED_IMAGE if enc in ("jpeg", "png") else IMAGE
        sch = w.register_msgdef(kind, MSGDEFS[kind])
        for side in ("left", "right"):
            topic = f"/s/{side}/image_raw" + ("/compressed" if kind == COMPRESSED_IMAGE else "")
            if kind == COMPRESSED_IMAGE:
                ok, buf = cv2.imencode("." + ("jpg" if enc == "jpeg" else "png"), img)
                fields = {"format": enc, "data": buf.tobytes()}
            else:
                fields = {"height": 24, "width": 32, "is_bigendian": 0, **_encoded(img, enc)}
            w.write_message(topic, sch, {"header": header(5, side), **fields}, log_time=5)
        w.finish()
    log = Log(tmp_path / "a.mcap")
    topics = detect_stereo(log)
    from vtr_cli.model.camera import StereoCalibration

    cal = StereoCalibration(32, 24, 30.0, 30.0, 16.0, 12.0, 0.1, "test")
    frame = next(iter(StereoStream(log, topics, cal)))
    inner = frame.left[10:14, 10:22].astype(int)
    outer = frame.left[1:5, 1:5].astype(int)
    assert abs(inner.mean() - 200) < 6 and abs(outer.mean() - 100) < 6


def test_ros_camera_info_yaml_pair(tmp_path):
    from vtr_cli.logs.calib import load_calibration

    for side, tx in (("left", 0.0), ("right", -60.0)):
        (tmp_path / f"{side}.yaml").write_text(
            "image_width: 640\nimage_height: 480\ncamera_name: " + side + "\n"
            "camera_matrix: {rows: 3, cols: 3, data: [500, 0, 320, 0, 500, 240, 0, 0, 1]}\n"
            "distortion_model: plumb_bob\n"
            "distortion_coefficients: {rows: 1, cols: 5, data: [-0.1, 0.01, 0, 0, 0]}\n"
            "rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}\n"
            f"projection_matrix: {{rows: 3, cols: 4, data: [500, 0, 320, {tx}, 0, 500, 240, 0, "
            "0, 0, 1, 0]}\n")
    cal = load_calibration([tmp_path / "left.yaml", tmp_path / "right.yaml"])
    assert cal.baseline_m == pytest.approx(0.12) and cal.needs_rectification
    assert (cal.width, cal.height, cal.fx_px) == (640, 480, 500.0)
    with pytest.raises(CalibrationError, match="two files"):
        load_calibration([tmp_path / "left.yaml"])


def test_a_chunk_listed_again_under_a_false_length_is_refused(tmp_path):
    """A summary listing one chunk 50 times, each listing saying the chunk takes no bytes:
    the listings did not overlap by their stated lengths, so all passed, and the library read
    the chunk once per listing (convert wrote 50,000 messages of a 1,000-message log). A
    listing's length is checked against the chunk record where it points."""
    path = mcap_chunk_listed(tmp_path / "listed.mcap", 50, 0)
    with pytest.raises(LogError, match=r"listed.mcap: its summary lists a chunk at byte \d+ "):
        Log(path)
