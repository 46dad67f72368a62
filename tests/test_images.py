"""Image files as the footage reader decodes them: the libspng path (:mod:`mvpose.io.images`)
gives exactly what OpenCV's reading gives, for every kind of PNG a user may have, and damaged
or foreign files fall back to OpenCV (and fail as before)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvpose.io import images
from mvpose.io.footage import read_image, read_mask
from mvpose.errors import InputError

RNG = np.random.default_rng(7)
RGB = RNG.integers(0, 256, (37, 53, 3), np.uint8)


def _png(arr, *params) -> bytes:
    ok, buf = cv2.imencode(".png", arr, list(params))
    assert ok
    return buf.tobytes()


def _palette_png() -> bytes:
    """An 8-bit palette PNG (cv2 cannot write one): written by hand with zlib."""
    import struct
    import zlib

    h, w = 9, 11
    pal = RNG.integers(0, 256, (16, 3), np.uint8)
    idx = RNG.integers(0, 16, (h, w), np.uint8)
    raw = b"".join(b"\x00" + idx[y].tobytes() for y in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    return (images.PNG_SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0))
            + chunk(b"PLTE", pal.tobytes()) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


KINDS = {
    "rgb": lambda: _png(RGB),
    "rgb, fastest compression": lambda: _png(RGB, cv2.IMWRITE_PNG_COMPRESSION, 0),
    "grey": lambda: _png(RGB[..., 0]),
    "rgba": lambda: _png(np.dstack([RGB, RGB[..., :1]])),
    "rgb 16-bit": lambda: _png(RGB.astype(np.uint16) * 257),
    "grey 16-bit": lambda: _png(RGB[..., 0].astype(np.uint16) * 257),
    "bilevel": lambda: _png(RGB[..., 0], cv2.IMWRITE_PNG_BILEVEL, 1),
    "palette": _palette_png,
    "jpeg": lambda: cv2.imencode(".jpg", RGB)[1].tobytes(),
}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_decoding_equals_opencv_for_every_kind_of_file(kind, monkeypatch):
    data = KINDS[kind]()
    arr = np.frombuffer(data, np.uint8)
    want_rgb = cv2.cvtColor(cv2.imdecode(arr, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    single = cv2.imdecode(arr, cv2.IMREAD_UNCHANGED)
    want_single = single[..., 0] if single.ndim == 3 else single
    fast_rgb, fast_single = images.decode_rgb(data), images.decode_single(data)
    monkeypatch.setattr(images, "_spng", lambda: None)  # the OpenCV path alone
    slow_rgb, slow_single = images.decode_rgb(data), images.decode_single(data)
    for got in (fast_rgb, slow_rgb):
        assert got.dtype == np.uint8 and got.shape == want_rgb.shape and got.flags["C_CONTIGUOUS"]
        np.testing.assert_array_equal(got, want_rgb)
    for got in (fast_single, slow_single):
        assert got.dtype == want_single.dtype
        np.testing.assert_array_equal(got, want_single)


def test_libspng_is_what_decodes_an_rgb_png():
    """The fast path is taken (a dependency that silently went missing would cost ~30 % of the
    footage's decoding): an 8-bit RGB PNG decodes without OpenCV."""
    assert images._spng() is not None
    assert images._png_fast(KINDS["rgb"]()) is not None


def test_bilevel_masks_are_left_to_opencv():
    """A 1-bit PNG (the masks segmenters write) is not given to libspng, which expands it about
    4x slower than OpenCV; 8-bit grey and palette files still are."""
    assert images._png_fast(KINDS["bilevel"]()) is None
    assert images._png_fast(KINDS["grey"]()) is not None and images._png_fast(_palette_png()) is not None
    assert images.decode_single(KINDS["bilevel"]()) is not None


@pytest.mark.parametrize("junk", [b"", b"\x89PNG\r\n\x1a\n" + b"\x00" * 40, KINDS["rgb"]()[:200], b"not an image"])
def test_damaged_files_fail_in_one_line_naming_the_file(tmp_path, junk):
    p = tmp_path / "000000.png"
    p.write_bytes(junk)
    with pytest.raises(InputError, match=f"{p}: not a readable image"):
        read_image(p)
    assert read_mask(p) is None


def test_missing_files(tmp_path):
    with pytest.raises(InputError, match="image file not found"):
        read_image(tmp_path / "nope.png")
    with pytest.raises(InputError, match="image file not found"):
        read_image(tmp_path)  # a folder
    assert read_mask(tmp_path / "nope.png") is None


@pytest.mark.parametrize("shape", [(37, 53, 3), (37, 53), (37, 53, 4)])
def test_jpeg_encoding_gives_opencvs_bytes(shape, monkeypatch):
    """The logged JPEG is the same file through libjpeg-turbo (imagecodecs) as through OpenCV."""
    img = RNG.integers(0, 256, shape, np.uint8)
    fast = images.encode_jpeg(img)
    assert images._jpeg_encoder() is not None
    monkeypatch.setattr(images, "_jpeg_encoder", lambda: None)
    slow = images.encode_jpeg(img)
    assert fast == slow and (fast.width, fast.height) == (53, 37)
