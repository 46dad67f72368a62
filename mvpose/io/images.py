"""Images on their way to the recording: JPEG encoding without rerun, so that the feature
process can encode while the main process fits (see :mod:`mvpose.producer`)."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

JPEG_QUALITY = 85  #: the quality of every logged image (about 24x smaller than raw RGB at 1080p)


@dataclass(frozen=True)
class JpegImage:
    """An image already encoded as JPEG (``data``), with its size in pixels."""

    data: bytes
    width: int
    height: int


def encode_jpeg(img: np.ndarray, quality: int = JPEG_QUALITY) -> JpegImage:
    """JPEG of an RGB (H, W, 3), RGBA or grey image; non-uint8 images are clipped to 0..255."""
    a = np.asarray(img)
    if a.dtype != np.uint8:
        a = np.clip(a, 0, 255).astype(np.uint8)
    if a.ndim == 3 and a.shape[2] == 3:
        a = cv2.cvtColor(a, cv2.COLOR_RGB2BGR)
    elif a.ndim == 3 and a.shape[2] == 4:
        a = cv2.cvtColor(a, cv2.COLOR_RGBA2BGR)
    ok, buf = cv2.imencode(".jpg", a, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - cv2 failure
        raise ValueError("JPEG encoding failed")
    return JpegImage(buf.tobytes(), int(a.shape[1]), int(a.shape[0]))
