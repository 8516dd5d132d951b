"""Decoding sensor_msgs Image and CompressedImage payloads to 8-bit grayscale for vision.

Encodings: mono8, mono16, 8/16-bit rgb, bgr, rgba, bgra, bayer_{rggb,bggr,gbrg,grbg}{8,16}, and
CompressedImage jpeg/png. 16-bit images are reduced to 8 bits by a fixed shift (4 bits when the
frame's values fit in 12 bits, else 8), so brightness stays comparable across frames.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np

from vtr_cli.errors import LimitError, LogError, quoted
from vtr_cli.model.camera import MAX_IMAGE_SIDE

# Limits no real camera reaches, checked before anything is decoded: 8K video is 33 MP, the
# largest machine-vision sensors about 45 MP; OpenCV's distortion models have at most 14
# coefficients. The pixel cap is not a memory cap (a 50 MP 16-bit RGBA image is 400 MB): an image
# decoded (width x height x channels x bytes a channel) is at most 64 MiB, which a 4K (3840x2160)
# 16-bit RGBA frame (66.4 MB) or a 45 MP mono8 sensor fits, and keeps a stereo pair with its
# copies under the 300 MB a run may take.
MAX_IMAGE_PIXELS = 50_000_000
MAX_IMAGE_BYTES = 64 * 2**20
MAX_DISTORTION_COEFFS = 14
_PNG = b"\x89PNG\r\n\x1a\n"
_JPEG = b"\xff\xd8"
# JPEG start-of-frame markers (they carry the size): C0-CF but DHT C4, JPG C8, DAC CC
_SOF = set(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}

# cv_bridge's mapping: OpenCV names a Bayer pattern by its second row's first two pixels
_BAYER = {
    "rggb": cv2.COLOR_BayerBG2GRAY,
    "bggr": cv2.COLOR_BayerRG2GRAY,
    "gbrg": cv2.COLOR_BayerGR2GRAY,
    "grbg": cv2.COLOR_BayerGB2GRAY,
}
_COLOR = {
    "rgb8": (3, cv2.COLOR_RGB2GRAY), "bgr8": (3, cv2.COLOR_BGR2GRAY),
    "rgba8": (4, cv2.COLOR_RGBA2GRAY), "bgra8": (4, cv2.COLOR_BGRA2GRAY),
    "rgb16": (3, cv2.COLOR_RGB2GRAY), "bgr16": (3, cv2.COLOR_BGR2GRAY),
    "rgba16": (4, cv2.COLOR_RGBA2GRAY), "bgra16": (4, cv2.COLOR_BGRA2GRAY),
}
ENCODINGS = ("mono8", "mono16", "8UC1", "16UC1", *_COLOR,
             *(f"bayer_{p}{b}" for p in _BAYER for b in (8, 16)))


def _to8(img: np.ndarray) -> np.ndarray:
    if img.dtype == np.uint8:
        return img
    shift = 4 if int(img.max(initial=0)) < 4096 else 8
    return (img >> shift).astype(np.uint8)


def decode_raw(width: int, height: int, encoding: str, step: int, data: bytes,
               is_bigendian: bool, where: str) -> np.ndarray:
    """A sensor_msgs/Image payload as an 8-bit grayscale array (height x width)."""
    if width <= 0 or height <= 0:
        raise LogError(f"{where}: image of zero size ({width}x{height}); the driver sent no pixels")
    enc = encoding.lower()
    if enc in ("mono8", "8uc1"):
        channels, depth = 1, 1
    elif enc in ("mono16", "16uc1"):
        channels, depth = 1, 2
    elif enc in _COLOR:
        channels, depth = _COLOR[enc][0], 2 if enc.endswith("16") else 1
    elif enc.startswith("bayer_") and enc[6:10] in _BAYER and enc[10:] in ("8", "16"):
        channels, depth = 1, 2 if enc.endswith("16") else 1
    else:
        raise LogError(f"{where}: unknown image encoding {quoted(encoding)}; supported: "
                       f"{', '.join(ENCODINGS)}")
    check_image_size(width, height, where, channels * depth)
    row = width * channels * depth
    if step < row or len(data) < step * (height - 1) + row:
        raise LogError(f"{where}: image data too short for {width}x{height} {encoding} "
                       f"(step {step}, {len(data)} bytes)")
    buf = np.frombuffer(data, dtype=np.uint8, count=step * (height - 1) + row)
    rows = np.lib.stride_tricks.as_strided(buf, shape=(height, row), strides=(step, 1))
    if depth == 2:
        dt = np.dtype(">u2" if is_bigendian else "<u2")
        pix = np.ascontiguousarray(rows).view(dt).astype(np.uint16)
    else:
        pix = rows
    img = pix.reshape(height, width, channels) if channels > 1 else pix.reshape(height, width)
    if enc in _COLOR:
        return _to8(cv2.cvtColor(np.ascontiguousarray(img), _COLOR[enc][1]))
    if enc.startswith("bayer_"):
        return cv2.cvtColor(np.ascontiguousarray(_to8(img)), _BAYER[enc[6:10]])
    return np.ascontiguousarray(_to8(img))


def check_image_size(width: int, height: int, where: str, pixel_bytes: int = 1) -> None:
    """Refuse an image larger than a real camera makes, in pixels or in bytes decoded
    (``pixel_bytes``: channels x bytes a channel), before its pixels are allocated."""
    if width > MAX_IMAGE_SIDE or height > MAX_IMAGE_SIDE or width * height > MAX_IMAGE_PIXELS:
        raise LimitError(f"{where}: a {width}x{height} image exceeds vtr's limit of "
                         f"{MAX_IMAGE_PIXELS / 1e6:g} megapixels and {MAX_IMAGE_SIDE} px a side "
                         "(no real camera's); the file is damaged or crafted")
    if width * height * pixel_bytes > MAX_IMAGE_BYTES:
        raise LimitError(f"{where}: a {width}x{height} image of {pixel_bytes} bytes a pixel "
                         f"decodes to {width * height * pixel_bytes} bytes, over vtr's limit of "
                         f"{MAX_IMAGE_BYTES} bytes decoded (no real camera's); the file is "
                         "damaged or crafted")


# PNG colour type -> channels OpenCV decodes it to (IMREAD_UNCHANGED): gray, -, RGB, palette
# (to BGR), gray + alpha (to BGRA), -, RGBA
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 4, 6: 4}


def compressed_size(data: bytes, where: str) -> tuple[int, int, int]:
    """(width, height, bytes a decoded pixel takes) from a PNG or JPEG header, without
    decoding; a LogError (corrupt) for anything else: a CompressedImage holds jpeg or png
    (compressed_image_transport)."""
    if data.startswith(_PNG) and len(data) >= 26 and data[12:16] == b"IHDR":
        width, height, depth, color = struct.unpack(">IIBB", data[16:26])
        return width, height, _PNG_CHANNELS.get(color, 4) * (2 if depth == 16 else 1)
    if data.startswith(_JPEG):
        i = 2
        while i + 4 <= len(data):
            if data[i] != 0xFF:
                break
            marker = data[i + 1]
            if marker == 0xFF:  # fill byte
                i += 1
                continue
            if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
                i += 2
                continue
            length = struct.unpack(">H", data[i + 2:i + 4])[0]
            if marker in _SOF:
                if i + 10 > len(data):
                    break
                precision, height, width, comps = struct.unpack(">BHHB", data[i + 4:i + 10])
                return width, height, max(comps, 1) * (2 if precision > 8 else 1)
            i += 2 + length
        raise LogError(f"{where}: JPEG without a readable frame header (corrupt)")
    raise LogError(f"{where}: compressed image is neither PNG nor JPEG (corrupt)")


def decode_compressed(fmt: str, data: bytes, where: str) -> np.ndarray:
    """A sensor_msgs/CompressedImage payload (jpeg or png) as 8-bit grayscale; its size is
    checked from the header before it is decoded."""
    if not data:
        raise LogError(f"{where}: compressed image is empty")
    width, height, pixel_bytes = compressed_size(data, where)
    check_image_size(width, height, where, pixel_bytes)
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype not in (np.uint8, np.uint16) or img.ndim not in (2, 3):
        raise LogError(f"{where}: cannot decode compressed image (format {quoted(fmt)})")
    if img.ndim == 3:
        if img.shape[2] not in (3, 4):
            raise LogError(f"{where}: compressed image with {img.shape[2]} channels")
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    return _to8(img)


def decode_image_message(msg, schema_name: str, where: str) -> np.ndarray:
    """A decoded Image or CompressedImage message as 8-bit grayscale."""
    try:
        if schema_name.endswith("CompressedImage"):
            return decode_compressed(msg.format, bytes(msg.data), where)
        return decode_raw(int(msg.width), int(msg.height), msg.encoding, int(msg.step),
                          bytes(msg.data), bool(msg.is_bigendian), where)
    except (AttributeError, TypeError, ValueError, OverflowError) as exc:  # a foreign definition
        raise LogError(f"{where}: not a standard sensor_msgs/{schema_name.rsplit('/', 1)[-1]} "
                       f"({exc}); re-record the log") from None


def encode_mono8(img: np.ndarray) -> dict:
    """Fields of a mono8 sensor_msgs/Image (without header) for an 8-bit array."""
    h, w = img.shape
    return {"height": h, "width": w, "encoding": "mono8", "is_bigendian": 0, "step": w,
            "data": np.ascontiguousarray(img, dtype=np.uint8).tobytes()}


def encode_compressed(img: np.ndarray, fmt: str, jpeg_quality: int = 90) -> dict:
    """Fields of a sensor_msgs/CompressedImage (without header): ``fmt`` is png or jpeg."""
    ext = {"png": ".png", "jpeg": ".jpg", "jpg": ".jpg"}[fmt]
    params = ([cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if ext == ".jpg"
              else [cv2.IMWRITE_PNG_COMPRESSION, 3])
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:  # pragma: no cover - OpenCV fails only without codecs
        raise LogError(f"cannot encode image as {fmt}")
    return {"format": "jpeg" if ext == ".jpg" else "png", "data": buf.tobytes()}
