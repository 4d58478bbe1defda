"""MarkerArray of the uncertainty boxes serialised to CDR with numpy, for publishing and bags.

Building 200 Marker messages and serialising them costs ~10 ms with the rosbags
typestore and ~50 ms with rclpy (per-field conversion of every nested message), more
than the whole pipeline. Every box marker has the same layout (same frame_id, ns and
empty sequences), so the serialised array is a fixed head (the DELETEALL marker) plus
one fixed-size block per box in which only the id, position, scale and colour differ.
The encoder serialises a template once with rosbags, finds those fields' byte offsets
by sentinel values, checks that consecutive blocks are byte-identical (CDR alignment
is relative to the stream start, so blocks tile only if their size keeps the phase),
and then writes every box's numbers with strided numpy views. If the template does
not tile, it falls back to the typestore serialiser (same bytes, slower).
The result is what ``rosbags`` ``serialize_cdr`` produces for the same message
(tested byte for byte), valid for a rosbag2 writer and for rclpy ``publish(bytes)``.
"""
from __future__ import annotations

import struct

import numpy as np

from .output_layout import box_arrays
from .pipeline import FrameEstimates

MSGTYPE = 'visualization_msgs/msg/MarkerArray'
_ID = 0x5A5A1234
_POS = (101.25, 202.5, 303.75)
_SCALE = (404.125, 505.0625, 606.03125)
_SEC, _NSEC = 0x1234567, 0x7654321


class MarkerArrayEncoder:
    """``encode(est)`` -> CDR bytes of the MarkerArray that ``bag.output_messages.marker_array`` builds."""

    def __init__(self, frame_id: str, box_color_scale_m: float = 0.2) -> None:
        self.frame_id, self.scale_m = frame_id, box_color_scale_m
        head1 = self._template(1)
        head2 = self._template(2)
        head0 = self._template(0)
        self._block = len(head1) - len(head0)
        blocks_equal = len(head2) - len(head1) == self._block and \
            head2[len(head1):] == head1[len(head0):] and head2[:len(head0)][8:] == head0[8:]
        self._head = bytearray(head0)
        block = head1[len(head0):]
        self._offsets = self._find(block) if blocks_equal else None
        self._proto = np.frombuffer(block, dtype=np.uint8)
        self._head_stamps = self._find_all(head0, struct.pack('<iI', _SEC, _NSEC))  # the DELETEALL marker's

    # ---------------------------------------------------------------- templates
    def _message(self, n: int, stamp_ns: int | None = None, est: FrameEstimates | None = None) -> object:
        from .bag.output_messages import marker_array
        if est is None:
            z = np.zeros((n, 3))
            lo = np.tile(np.array(_POS) - 0.5 * np.array(_SCALE), (n, 1))
            hi = np.tile(np.array(_POS) + 0.5 * np.array(_SCALE), (n, 1))
            est = FrameEstimates.from_arrays(_SEC * 1_000_000_000 + _NSEC, np.full(n, _ID), z, lo, hi,
                                             np.zeros((n, 3, 3)), np.zeros(n, np.int64))
        return marker_array(est, self.frame_id, self.scale_m)

    def _template(self, n: int) -> bytes:
        from .bag.writer import TYPESTORE
        return bytes(TYPESTORE.serialize_cdr(self._message(n), MSGTYPE))

    @staticmethod
    def _find_all(buf: bytes, pattern: bytes) -> list[int]:
        out, i = [], buf.find(pattern)
        while i >= 0:
            out.append(i)
            i = buf.find(pattern, i + 1)
        return out

    def _find(self, block: bytes) -> dict[str, int] | None:
        """Byte offsets in one box block of the id, position, scale, colour and stamp."""
        want = {'id': struct.pack('<I', _ID), 'pos': struct.pack('<3d', *_POS),
                'scale': struct.pack('<3d', *_SCALE), 'stamp': struct.pack('<iI', _SEC, _NSEC)}
        offsets = {}
        for name, pattern in want.items():
            hits = self._find_all(block, pattern)
            if len(hits) != 1:
                return None
            offsets[name] = hits[0]
        return offsets

    # ---------------------------------------------------------------- encode
    def encode(self, est: FrameEstimates) -> bytes:
        n = len(est)
        if self._offsets is None:  # no fixed tiling for this frame_id: the slow, general path
            from .bag.writer import TYPESTORE
            return bytes(TYPESTORE.serialize_cdr(self._message(n, est=est), MSGTYPE))
        centre, size, rgba = box_arrays(est, self.scale_m)
        sec, nsec = est.stamp_ns // 1_000_000_000, est.stamp_ns % 1_000_000_000
        head = bytearray(self._head)
        # the array length (uint32 after the 4-byte encapsulation header) and the DELETEALL marker's stamp
        struct.pack_into('<I', head, 4, n + 1)
        for off in self._head_stamps:
            struct.pack_into('<iI', head, off, sec, nsec)
        blocks = np.tile(self._proto, (n, 1))
        o = self._offsets
        blocks[:, o['id']:o['id'] + 4] = est.ids.astype('<i4').view(np.uint8).reshape(n, 4)
        blocks[:, o['pos']:o['pos'] + 24] = centre.astype('<f8').view(np.uint8).reshape(n, 24)
        blocks[:, o['scale']:o['scale'] + 24] = size.astype('<f8').view(np.uint8).reshape(n, 24)
        stamp = np.frombuffer(struct.pack('<iI', sec, nsec), np.uint8)
        blocks[:, o['stamp']:o['stamp'] + 8] = stamp
        colour = o['scale'] + 24  # ColorRGBA follows the scale Vector3 in the Marker definition
        blocks[:, colour:colour + 16] = rgba.astype('<f4').view(np.uint8).reshape(n, 16)
        return bytes(head) + blocks.tobytes()
