"""The one image loader: files or arrays in, 8-bit BGR (OpenCV's convention) out."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from .atomic import write_atomically
from .errors import STEP_READ, StepError

ImageInput = str | os.PathLike | np.ndarray


def _looks_truncated(data: bytes) -> str | None:
    """Why the bytes look cut off, for the formats where OpenCV decodes a partial file quietly.

    JPEG: the last scan (SOS marker) must be followed by an end-of-image marker; entropy-coded data
    can't hold one (0xFF is always stuffed), and data after the marker (phones append trailers and
    motion-photo videos) is fine. PNG: the IEND chunk, with its fixed CRC, must be there.
    """
    if data[:3] == b"\xff\xd8\xff" and data.rfind(b"\xff\xd9") < data.rfind(b"\xff\xda"):
        return "JPEG data ends before its end-of-image marker (truncated file)"
    if data[:8] == b"\x89PNG\r\n\x1a\n" and b"IEND\xaeB`\x82" not in data:
        return "PNG data ends before its IEND chunk (truncated file)"
    return None


def to_bgr8(image: np.ndarray, source: str | None = None) -> np.ndarray:
    """Convert any 2-D or 3-D image array to 8-bit, 3-channel BGR.

    Accepts greyscale (H, W) or (H, W, 1), BGR (H, W, 3) and BGRA (H, W, 4) arrays of
    uint8, uint16 (scaled by 1/257) or float (0..1, or 0..255 where values exceed 1). Alpha is dropped.
    """
    if not isinstance(image, np.ndarray):
        raise StepError(STEP_READ, f"expected a numpy array, got {type(image).__name__}", source)
    if image.ndim not in (2, 3) or image.size == 0 or min(image.shape[:2]) < 1:
        raise StepError(STEP_READ, f"not an image array (shape {image.shape})", source)
    if image.ndim == 3 and image.shape[2] not in (1, 3, 4):
        raise StepError(STEP_READ, f"{image.shape[2]} channels; expected 1, 3 or 4", source)
    if image.dtype == np.uint8:
        img = image
    elif image.dtype == np.uint16:
        img = (image.astype(np.float32) / 257.0 + 0.5).astype(np.uint8)
    elif np.issubdtype(image.dtype, np.floating):
        if not np.isfinite(image).all():
            raise StepError(STEP_READ, "image holds NaN or infinite values", source)
        # Floats are taken as 0..1 (scikit-image's convention) unless they exceed 1, then as 0..255.
        top = 255.0 if image.max() > 1.0 else 1.0
        img = (np.clip(image / top, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    elif image.dtype == np.bool_:
        img = image.astype(np.uint8) * 255
    else:
        raise StepError(STEP_READ, f"unsupported pixel type {image.dtype}", source)
    if img.ndim == 2 or img.shape[2] == 1:
        return cv2.cvtColor(np.ascontiguousarray(img.reshape(img.shape[:2])), cv2.COLOR_GRAY2BGR)
    if img.shape[2] == 4:
        return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGRA2BGR)
    return np.ascontiguousarray(img)


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as 8-bit BGR.

    Handles 8- and 16-bit, greyscale, palette and RGBA files. Raises StepError (step
    "read image", naming the file) for a missing, empty, truncated or non-image file.
    """
    source = os.fspath(path)
    p = Path(source)
    if not p.exists():
        raise StepError(STEP_READ, "file does not exist", source)
    if not p.is_file():
        raise StepError(STEP_READ, "not a file", source)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise StepError(STEP_READ, f"cannot read file ({exc.strerror})", source) from None
    if not data:
        raise StepError(STEP_READ, "file is empty", source)
    return decode_image(data, source)


def decode_image(data: bytes, source: str | None = None) -> np.ndarray:
    """Decode an encoded image (file contents, an upload) as 8-bit BGR; StepError if it can't be."""
    if not data:
        raise StepError(STEP_READ, "no image data (empty)", source)
    truncated = _looks_truncated(data)
    if truncated:
        raise StepError(STEP_READ, truncated, source)
    # ANYDEPTH keeps 16-bit depth for to_bgr8 to convert on purpose; ANYCOLOR keeps grey images
    # grey and expands palettes; unlike IMREAD_UNCHANGED both apply the EXIF orientation, so a
    # phone portrait stored sideways is read upright.
    try:
        decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR)
    except cv2.error as exc:  # e.g. an image above OpenCV's pixel limit (a decompression bomb)
        raise StepError(STEP_READ, f"OpenCV refused to decode it ({str(exc).strip().splitlines()[-1]})", source) from None
    if decoded is None:
        raise StepError(STEP_READ, "not an image OpenCV can decode (unknown format or corrupt data)", source)
    return to_bgr8(decoded, source)


def load(image: ImageInput) -> tuple[np.ndarray, str | None]:
    """An image given as a path or an array, as (BGR uint8 array, source name or None)."""
    if isinstance(image, np.ndarray):
        return to_bgr8(image), None
    if isinstance(image, (str, os.PathLike)):
        return read_image(image), os.fspath(image)
    raise StepError(STEP_READ, f"expected a path or a numpy array, got {type(image).__name__}")


def write_image_atomic(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write an image so that `path` is either the old file or the whole new one."""
    path = Path(path)
    ok, buf = cv2.imencode(path.suffix or ".png", image)
    if not ok:
        raise OSError(f"could not encode image for {path}")
    write_atomically(path, lambda tmp: tmp.write_bytes(buf.tobytes()))
