"""Uploaded images: checked before decoding, then decoded by emrec's one image loader.

An upload is limited in bytes (the app refuses larger bodies before reading them) and in pixels:
a small PNG or JPEG can declare a huge canvas (a "decompression bomb", a few MB that decode to
gigabytes), so the declared size is read from the header of the common formats first and refused
above `DEFAULT_MAX_PIXELS`. Then the bytes go through `emrec.imageio.read_image`, the loader the
CLI uses, so uploads get the same checks (truncated JPEG/PNG, EXIF orientation, 16-bit, alpha).
"""

from __future__ import annotations

import os
import struct
import tempfile

import numpy as np

from ..errors import STEP_READ, StepError
from ..imageio import read_image

#: Default upload limit in bytes (10 MiB: a large phone photo).
DEFAULT_MAX_BYTES = 10 * 1024 * 1024

#: Default limit of declared pixels (width x height): 64 megapixels.
DEFAULT_MAX_PIXELS = 64_000_000


def declared_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from the header of a PNG, JPEG, WebP, BMP, GIF or TIFF, else None.

    Only the header is read; None for other formats (PNM and the like store every pixel, so their
    size is bounded by the byte limit) and for headers too short or malformed to tell.
    """
    try:
        if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR":
            return struct.unpack(">II", data[16:24])
        if data[:3] == b"\xff\xd8\xff":
            return _jpeg_size(data)
        if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
            return _webp_size(data)
        if data[:2] == b"BM":
            w, h = struct.unpack("<ii", data[18:26])
            return abs(w), abs(h)
        if data[:6] in (b"GIF87a", b"GIF89a"):
            return struct.unpack("<HH", data[6:10])
        if data[:4] in (b"II*\x00", b"MM\x00*"):
            return _tiff_size(data)
    except struct.error:
        return None
    return None


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        length = struct.unpack(">H", data[i + 2:i + 4])[0]
        # Start-of-frame markers (not DHT C4, JPG C8, DAC CC) hold height then width.
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            h, w = struct.unpack(">HH", data[i + 5:i + 9])
            return w, h
        i += 2 + length
    return None


def _webp_size(data: bytes) -> tuple[int, int] | None:
    chunk = data[12:16]
    if chunk == b"VP8X":
        w = int.from_bytes(data[24:27], "little") + 1
        h = int.from_bytes(data[27:30], "little") + 1
        return w, h
    if chunk == b"VP8L":
        bits = int.from_bytes(data[21:25], "little")
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if chunk == b"VP8 ":
        w, h = struct.unpack("<HH", data[26:30])
        return w & 0x3FFF, h & 0x3FFF
    return None


def _tiff_size(data: bytes) -> tuple[int, int] | None:
    order = "<" if data[:2] == b"II" else ">"
    offset = struct.unpack(order + "I", data[4:8])[0]
    count = struct.unpack(order + "H", data[offset:offset + 2])[0]
    size = {}
    for k in range(count):
        entry = data[offset + 2 + 12 * k: offset + 14 + 12 * k]
        tag, kind = struct.unpack(order + "HH", entry[:4])
        if tag in (256, 257):  # ImageWidth, ImageLength: SHORT (3) or LONG (4)
            size[tag] = struct.unpack(order + ("H" if kind == 3 else "I"), entry[8:10] if kind == 3 else entry[8:12])[0]
    return (size[256], size[257]) if 256 in size and 257 in size else None


def decode_upload(data: bytes, name: str, max_pixels: int = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """The uploaded bytes as an 8-bit BGR image; StepError (step "read image", naming the upload) if not one."""
    if not data:
        raise StepError(STEP_READ, "the uploaded file is empty", name)
    size = declared_size(data)
    if size is not None and size[0] * size[1] > max_pixels:
        raise StepError(STEP_READ, f"the image declares {size[0]}x{size[1]} pixels, more than the "
                                   f"{max_pixels / 1e6:g} megapixels this server accepts", name)
    # emrec's loader reads files; a temporary file costs far less than the recognition itself.
    fd, tmp = tempfile.mkstemp(prefix="emrec-upload-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        try:
            return read_image(tmp)
        except StepError as exc:
            raise StepError(exc.step, exc.reason, name) from None
        except Exception as exc:  # cv2.error for images beyond OpenCV's own limits
            raise StepError(STEP_READ, f"not an image OpenCV can decode ({type(exc).__name__})", name) from None
    finally:
        os.unlink(tmp)
