import cv2
import numpy as np
import pytest

from vtr_cli.errors import LogError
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


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_of_a_flat_image(pattern):
    flat = np.full((8, 8), 120, np.uint8)
    got = decode_raw(8, 8, f"bayer_{pattern}8", 8, flat.tobytes(), False, "t")
    assert got.shape == (8, 8) and abs(int(got[4, 4]) - 120) <= 2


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
    with pytest.raises(LogError, match="cannot decode"):
        decode_compressed("jpeg", b"not a jpeg", "/cam/image_raw/compressed")
