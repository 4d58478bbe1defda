"""sensor_msgs/Image and CompressedImage -> 8-bit grey numpy image.

Raw encodings: mono8, mono16 (scaled by 1/256), 8UC1, rgb8, bgr8, rgba8, bgra8
(converted to grey); compressed: whatever OpenCV decodes (png, jpeg). Every
failure is an :class:`ImageDecodeError` whose message says in one line what is
wrong (unknown encoding, data shorter than height x step, undecodable bytes).
"""
from __future__ import annotations

import struct
import zlib
from typing import Any

import cv2
import numpy as np

from ..errors import ImageDecodeError


__all__ = ['ImageDecodeError', 'decode_image', 'decode_compressed_pixels', 'png_damage']


_CHANNELS = {'mono8': 1, '8uc1': 1, 'mono16': 1, '16uc1': 1, 'rgb8': 3, 'bgr8': 3, 'rgba8': 4, 'bgra8': 4}


def decode_image(msg: Any) -> np.ndarray:
    """(H, W) uint8 grey image of a sensor_msgs/Image or CompressedImage (duck-typed by its fields)."""
    if hasattr(msg, 'format') and not hasattr(msg, 'encoding'):
        return _decode_compressed(msg)
    return _decode_raw(msg)


def _decode_compressed(msg: Any) -> np.ndarray:
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8) if not isinstance(msg.data, np.ndarray) \
        else msg.data.astype(np.uint8, copy=False).reshape(-1)
    return _to_grey(decode_compressed_pixels(data, msg.format))


def decode_compressed_pixels(data: np.ndarray, fmt: str) -> np.ndarray:
    """The pixels of a CompressedImage's ``data`` (1-D uint8) as OpenCV decodes them (grey, BGR or BGRA,
    8 or 16 bit), with nothing on stderr; ImageDecodeError in one line otherwise."""
    if data.size == 0:
        raise ImageDecodeError(f'CompressedImage ({fmt!r}) has no data')
    broken = png_damage(data)
    if broken:
        raise ImageDecodeError(f'CompressedImage ({fmt!r}, {data.size} bytes) could not be decoded: {broken}')
    img = _quiet_imdecode(data)
    if img is None:
        raise ImageDecodeError(f'CompressedImage ({fmt!r}, {data.size} bytes) could not be decoded')
    return img


_PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


def png_damage(data: np.ndarray) -> str | None:
    """Why PNG bytes are damaged (a chunk cut short or failing its CRC, no IHDR first, no IEND), or None.

    libpng prints its own line on stderr for such data before OpenCV gives up, which no log level
    silences; checking the chunk CRCs (PNG spec §5.3) first keeps that line out. Not PNG: None."""
    raw = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
    if not raw.startswith(_PNG_SIGNATURE):
        return None
    pos, first = len(_PNG_SIGNATURE), True
    while pos + 12 <= len(raw):
        length, kind = struct.unpack_from('>I4s', raw, pos)
        end = pos + 12 + length
        if end > len(raw):
            return f'png chunk {kind.decode("latin-1")} cut short ({len(raw) - pos - 12} of {length} bytes)'
        (crc,) = struct.unpack_from('>I', raw, end - 4)
        if zlib.crc32(raw[pos + 4:end - 4]) != crc:
            return f'png chunk {kind.decode("latin-1")} fails its CRC (corrupt data)'
        if first and kind != b'IHDR':
            return 'png does not start with an IHDR chunk'
        if kind == b'IEND':
            return None
        pos, first = end, False
    return 'png data cut short (no IEND chunk)'


def _quiet_imdecode(data: np.ndarray) -> np.ndarray | None:
    """cv2.imdecode without OpenCV's own stderr lines for broken data (we raise one line instead)."""
    logging = cv2.utils.logging
    level = logging.getLogLevel()
    logging.setLogLevel(logging.LOG_LEVEL_SILENT)
    try:
        return cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    finally:
        logging.setLogLevel(level)


def _decode_raw(msg: Any) -> np.ndarray:
    enc = str(msg.encoding).lower()
    if enc not in _CHANNELS:
        raise ImageDecodeError(f'Image encoding {msg.encoding!r} is not supported (use one of '
                               f'{", ".join(sorted(_CHANNELS))})')
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    depth = 2 if enc in ('mono16', '16uc1') else 1
    row = w * _CHANNELS[enc] * depth
    if h <= 0 or w <= 0 or step < row:
        raise ImageDecodeError(f'Image header is inconsistent: {w}x{h}, step {step} < {row} bytes per row')
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1) if not isinstance(msg.data, (bytes, bytearray)) \
        else np.frombuffer(msg.data, dtype=np.uint8)
    if data.size < h * step:
        raise ImageDecodeError(f'Image data is {data.size} bytes, shorter than its header claims '
                               f'({h} rows x {step} bytes = {h * step})')
    rows = data[:h * step].reshape(h, step)[:, :row]
    if depth == 2:
        order = '>u2' if int(getattr(msg, 'is_bigendian', 0)) else '<u2'
        img16 = rows.copy().view(order).reshape(h, w)
        return (img16 >> 8).astype(np.uint8)
    img = rows.reshape(h, w, _CHANNELS[enc]) if _CHANNELS[enc] > 1 else rows.reshape(h, w)
    if enc.startswith('rgb'):
        img = img[..., [2, 1, 0]]
    return _to_grey(np.ascontiguousarray(img))


def _to_grey(img: np.ndarray) -> np.ndarray:
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    if img.dtype != np.uint8:
        raise ImageDecodeError(f'decoded image has unsupported depth {img.dtype}')
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    return img
