import struct

import cv2
import numpy as np
import pytest

from vtr_cli.errors import LimitError, LogError
from vtr_cli.logs.images import decode_compressed, decode_raw, encode_compressed, encode_mono8


def gray():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (6, 8), dtype=np.uint8)


def test_mono8_with_row_padding():
    img = gray()
    padded = np.zeros((6, 12), np.uint8)
    padded[:, :8] = img
    got = decode_raw(8, 6, "mono8", 12, padded.tobytes(), False, "t")
    np.testing.assert_array_equal(got, img)
    f = encode_mono8(img)
    np.testing.assert_array_equal(decode_raw(f["width"], f["height"], f["encoding"], f["step"],
                                             f["data"], False, "t"), img)


@pytest.mark.parametrize("big_endian", [False, True])
def test_mono16_is_shifted_to_8_bits(big_endian):
    img16 = (gray().astype(np.uint16) << 8) | 0x3F  # uses all 16 bits
    data = img16.astype(">u2" if big_endian else "<u2").tobytes()
    got = decode_raw(8, 6, "mono16", 16, data, big_endian, "t")
    np.testing.assert_array_equal(got, gray())
    img12 = gray().astype(np.uint16) << 4  # a 12-bit sensor
    np.testing.assert_array_equal(decode_raw(8, 6, "16UC1", 16, img12.tobytes(), False, "t"),
                                  gray())


@pytest.mark.parametrize("enc,code,ch", [("rgb8", cv2.COLOR_GRAY2RGB, 3),
                                         ("bgr8", cv2.COLOR_GRAY2BGR, 3),
                                         ("rgba8", cv2.COLOR_GRAY2RGBA, 4),
                                         ("bgra8", cv2.COLOR_GRAY2BGRA, 4)])
def test_color_encodings(enc, code, ch):
    img = gray()
    color = cv2.cvtColor(img, code)
    got = decode_raw(8, 6, enc, 8 * ch, color.tobytes(), False, "t")
    np.testing.assert_allclose(got.astype(int), img.astype(int), atol=1)


def bayer_mosaic(pattern: str, rgb=(200, 100, 30), size=16) -> np.ndarray:
    """What a sensor with colour filter ``pattern`` (its 2x2 cell, row by row) records of a
    uniform colour: each pixel keeps only its filter's channel."""
    value = dict(zip("rgb", rgb, strict=True))
    m = np.zeros((size, size), np.uint8)
    for k, c in enumerate(pattern):
        m[k // 2::2, k % 2::2] = value[c]
    return m


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_patterns_are_told_apart(pattern):
    # a flat grey scene gives the same image under every pattern (the old test could not fail);
    # a coloured one only decodes to its grey (BT.601 weights, as OpenCV) under its own pattern
    r, g, b = 200, 100, 30
    grey = 0.299 * r + 0.587 * g + 0.114 * b
    m = bayer_mosaic(pattern, (r, g, b))
    for other in ("rggb", "bggr", "gbrg", "grbg"):
        got = int(decode_raw(16, 16, f"bayer_{other}8", 16, m.tobytes(), False, "t")[8, 8])
        if other == pattern:
            assert abs(got - grey) <= 1, other  # rounding to 8 bits
        else:
            assert abs(got - grey) > 1, other


def test_compressed_round_trip():
    img = gray()
    png = encode_compressed(img, "png")
    np.testing.assert_array_equal(decode_compressed(png["format"], png["data"], "t"), img)
    jpg = encode_compressed(np.full((16, 16), 90, np.uint8), "jpeg")
    assert abs(int(decode_compressed("jpeg", jpg["data"], "t")[8, 8]) - 90) <= 2


@pytest.mark.parametrize("args,match", [
    ((0, 6, "mono8", 0, b""), "zero size"),
    ((8, 6, "yuv422", 16, b"\0" * 96), "unknown image encoding 'yuv422'"),
    ((8, 6, "mono8", 8, b"\0" * 20), "too short"),
])
def test_bad_images(args, match):
    with pytest.raises(LogError, match=match):
        decode_raw(*args, False, "/cam/image_raw")
    with pytest.raises(LogError, match="neither PNG nor JPEG"):
        decode_compressed("jpeg", b"not a jpeg", "/cam/image_raw/compressed")


def test_size_limits_are_checked_before_decoding():
    # issue 16 item 1: a 5 KB PNG of 20000 x 20000 16-bit RGBA pixels took 6 GB to decode
    import zlib
    w = h = 20000
    ihdr = struct.pack(">IIBBBBB", w, h, 16, 6, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    png = (b"\x89PNG\r\n\x1a\n" + struct.pack(">I", len(ihdr)) + chunk
           + struct.pack(">I", zlib.crc32(chunk)) + b"\0" * 5000)
    with pytest.raises(LimitError, match="20000x20000 image exceeds vtr's limit of 50 "
                                         "megapixels"):
        decode_compressed("png", png, "t")
    big = cv2.imencode(".jpg", np.zeros((8, 16), np.uint8))[1].tobytes()
    at = big.index(b"\xff\xc0")  # the JPEG frame header: height, width at +5, +7
    big = big[:at + 5] + struct.pack(">HH", 60000, 60000) + big[at + 9:]
    with pytest.raises(LimitError, match="60000x60000"):
        decode_compressed("jpeg", big, "t")
    with pytest.raises(LimitError, match="16384 px a side"):
        decode_raw(20000, 2, "mono8", 20000, b"\0" * 40000, False, "t")


def test_a_float_tiff_is_corrupt_not_a_crash():
    # issue 16 item 2: OverflowError from a 32-bit float TIFF in a CompressedImage
    ok, tif = cv2.imencode(".tiff", np.full((4, 4), 1e30, np.float32))
    assert ok
    with pytest.raises(LogError, match="neither PNG nor JPEG"):
        decode_compressed("tiff", tif.tobytes(), "t")
