"""Image and CompressedImage messages decoded to grey, and one-line errors for the ones that cannot be."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from wavy_triangulation.errors import ImageDecodeError
from wavy_triangulation.frames.image_decode import decode_image


def _raw(img: np.ndarray, enc: str, step: int | None = None, data: bytes | None = None) -> SimpleNamespace:
    h, w = img.shape[:2]
    return SimpleNamespace(encoding=enc, height=h, width=w, step=step or img.strides[0], is_bigendian=0,
                           data=np.frombuffer(data if data is not None else img.tobytes(), dtype=np.uint8))


def test_raw_encodings_decode_to_the_same_grey() -> None:
    rng = np.random.default_rng(0)
    grey = rng.integers(0, 256, (6, 9), dtype=np.uint8)
    assert np.array_equal(decode_image(_raw(grey, 'mono8')), grey)
    assert np.array_equal(decode_image(_raw(grey.astype(np.uint16) << 8, 'mono16')), grey)
    bgr = np.dstack([grey] * 3)
    assert np.array_equal(decode_image(_raw(bgr, 'bgr8')), grey)
    assert np.array_equal(decode_image(_raw(bgr, 'rgb8')), grey)
    padded = np.zeros((6, 12), np.uint8)
    padded[:, :9] = grey
    assert np.array_equal(decode_image(_raw(grey, 'mono8', step=12, data=padded.tobytes())), grey)


def test_bad_images_are_one_line_errors() -> None:
    grey = np.zeros((6, 9), np.uint8)
    with pytest.raises(ImageDecodeError, match='shorter than its header'):
        decode_image(_raw(grey, 'mono8', data=grey.tobytes()[:30]))
    with pytest.raises(ImageDecodeError, match="encoding 'yuv422'"):
        decode_image(_raw(grey, 'yuv422'))
    with pytest.raises(ImageDecodeError, match='could not be decoded'):
        decode_image(SimpleNamespace(format='png', data=np.frombuffer(b'\x89PNG garbage', np.uint8)))


def test_a_damaged_png_is_one_line_and_libpng_prints_nothing(capfd: pytest.CaptureFixture[str]) -> None:
    import cv2
    img = (np.random.default_rng(0).random((48, 64)) * 255).astype(np.uint8)
    good = cv2.imencode('.png', img)[1].tobytes()
    flipped = bytearray(good)
    flipped[60] ^= 0xFF  # inside the IDAT chunk: zlib's check (and the chunk CRC) fail
    for data, why in ((bytes(flipped), 'CRC'), (good[:len(good) // 2], 'cut short')):
        with pytest.raises(ImageDecodeError, match=why):
            decode_image(SimpleNamespace(format='png', data=np.frombuffer(data, np.uint8)))
    assert np.array_equal(decode_image(SimpleNamespace(format='png', data=np.frombuffer(good, np.uint8))), img)
    out, err = capfd.readouterr()
    assert 'libpng' not in err + out, err
