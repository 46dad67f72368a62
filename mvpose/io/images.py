"""Image files in and images out: decoding the footage's image files (PNG through libspng, which
decodes a 1080p frame about 30 % faster than OpenCV's libpng, everything else through OpenCV), and
JPEG encoding without rerun, so that the feature process can encode while the main process fits
(see :mod:`mvpose.workers`)."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

JPEG_QUALITY = 85  #: the quality of every logged image (about 24x smaller than raw RGB at 1080p)


@dataclass(frozen=True)
class JpegImage:
    """An image already encoded as JPEG (``data``), with its size in pixels."""

    data: bytes
    width: int
    height: int


def encode_jpeg(img: np.ndarray, quality: int = JPEG_QUALITY) -> JpegImage:
    """JPEG of an RGB (H, W, 3), RGBA or grey image; non-uint8 images are clipped to 0..255.
    libjpeg-turbo through imagecodecs where it is there (RGB taken as it is: the same bytes as
    OpenCV's, which first swaps the channels, in ~60 % of the time), else OpenCV."""
    a = np.asarray(img)
    if a.dtype != np.uint8:
        a = np.clip(a, 0, 255).astype(np.uint8)
    if a.ndim == 3 and a.shape[2] == 4:
        a = np.ascontiguousarray(a[..., :3])
    encode = _jpeg_encoder()
    if encode is not None and (a.ndim == 2 or a.shape[2] == 3):
        return JpegImage(bytes(encode(np.ascontiguousarray(a), level=int(quality))), int(a.shape[1]), int(a.shape[0]))
    if a.ndim == 3:
        a = cv2.cvtColor(a, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", a, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - cv2 failure
        raise ValueError("JPEG encoding failed")
    return JpegImage(buf.tobytes(), int(a.shape[1]), int(a.shape[0]))


@cache
def _jpeg_encoder():
    """imagecodecs' libjpeg-turbo encoder, or None without imagecodecs (OpenCV then encodes)."""
    try:
        from imagecodecs import jpeg8_encode
    except Exception:  # noqa: BLE001 - pragma: no cover - imagecodecs missing or broken: OpenCV does it all
        return None
    return jpeg8_encode


@cache
def _spng():
    """libspng's decoder as imagecodecs wraps it (imported on first use: only the process that
    reads the footage needs it), or None without imagecodecs: every file then goes through OpenCV."""
    try:
        from imagecodecs import spng_decode
    except Exception:  # noqa: BLE001 - pragma: no cover - imagecodecs missing or broken: OpenCV does it all
        return None
    return spng_decode


#: where a PNG's bit depth sits: the signature (8 bytes), the IHDR chunk's length and type (8),
#: its width and height (8)
_PNG_BIT_DEPTH_AT = 24


def _png_fast(data: bytes) -> np.ndarray | None:
    """An 8-bit PNG decoded by libspng (RGB/RGBA as it is stored, grey as (H, W)), or None
    where libspng is missing or does not take the file (16-bit, damaged: OpenCV then decides).
    PNGs of 1, 2 or 4 bits a sample (the bilevel masks segmenters write) go to OpenCV too:
    libspng expands them about 4x slower than libpng (a 1080x1920 bilevel mask 12-23 ms against
    3-5), to the same pixels."""
    fast = data.startswith(PNG_SIGNATURE) and len(data) > _PNG_BIT_DEPTH_AT and data[_PNG_BIT_DEPTH_AT] == 8
    decode = _spng() if fast else None
    if decode is None:
        return None
    try:
        img = decode(data)
    except Exception:  # noqa: BLE001 - any failure: OpenCV's reading decides (and reports)
        return None
    return img if img.dtype == np.uint8 else None


def decode_rgb(data: bytes) -> np.ndarray | None:
    """An image file's bytes as RGB uint8 (H, W, 3), as OpenCV's ``IMREAD_COLOR`` reads it
    (grey made three channels, alpha dropped, 16 bits scaled to 8); None when unreadable."""
    img = _png_fast(data)
    if img is not None and img.ndim == 3 and img.shape[2] == 3:
        return img
    if img is not None and img.ndim == 3 and img.shape[2] == 4:
        return np.ascontiguousarray(img[..., :3])
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    return None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def decode_single(data: bytes) -> np.ndarray | None:
    """A mask or label map file's bytes as one uint8 channel (H, W): a grey file as it is, the
    first channel of a colour one (OpenCV's ``IMREAD_UNCHANGED`` order: blue); None when unreadable."""
    img = _png_fast(data)
    if img is not None and img.ndim == 2:
        return img
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if img is None:
        return None
    return img[..., 0] if img.ndim == 3 else img
