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
from typing import Any

import numpy as np

from ..pipeline import FrameEstimates
from .layout import box_arrays
from .typestore import TYPESTORE, header

MSGTYPE = 'visualization_msgs/msg/MarkerArray'
_ID = 0x5A5A1234
_POS = (101.25, 202.5, 303.75)
_SCALE = (404.125, 505.0625, 606.03125)
_SEC, _NSEC = 0x1234567, 0x7654321


def marker_array_message(stamp_ns: int, frame_id: str, ids: np.ndarray, centre: np.ndarray, size: np.ndarray,
                         rgba: np.ndarray) -> Any:
    """visualization_msgs/MarkerArray (typestore message): DELETEALL, then one CUBE per box.

    ``ids`` (M,), box ``centre`` (M, 3) and ``size`` (M, 3) in m, colour ``rgba`` (M, 4) in [0, 1]
    (:func:`.layout.box_arrays`). The general, slow builder: :class:`MarkerArrayEncoder` gives its bytes."""
    t = TYPESTORE.types
    marker = t['visualization_msgs/msg/Marker']
    vec3, quat = t['geometry_msgs/msg/Vector3'], t['geometry_msgs/msg/Quaternion']
    point, pose = t['geometry_msgs/msg/Point'], t['geometry_msgs/msg/Pose']
    color, duration = t['std_msgs/msg/ColorRGBA'], t['builtin_interfaces/msg/Duration']
    texture = t['sensor_msgs/msg/CompressedImage'](header=header(0, ''), format='', data=np.zeros(0, np.uint8))
    mesh = t['visualization_msgs/msg/MeshFile'](filename='', data=np.zeros(0, np.uint8))

    def make(mid: int, action: int, c: np.ndarray, s: np.ndarray, col: tuple[float, ...]) -> Any:
        return marker(header=header(stamp_ns, frame_id), ns='wavy_triangulation', id=mid, type=marker.CUBE,
                      action=action, pose=pose(position=point(x=float(c[0]), y=float(c[1]), z=float(c[2])),
                                               orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0)),
                      scale=vec3(x=float(s[0]), y=float(s[1]), z=float(s[2])),
                      color=color(r=col[0], g=col[1], b=col[2], a=col[3]), lifetime=duration(sec=0, nanosec=0),
                      frame_locked=False, points=[], colors=[], texture_resource='', texture=texture,
                      uv_coordinates=[], text='', mesh_resource='', mesh_file=mesh,
                      mesh_use_embedded_materials=False)

    zero = np.zeros(3)
    markers = [make(0, marker.DELETEALL, zero, zero, (0.0, 0.0, 0.0, 0.0))]
    markers += [make(int(i), marker.ADD, c, s, tuple(float(v) for v in col))
                for i, c, s, col in zip(ids, centre, size, rgba)]
    return t['visualization_msgs/msg/MarkerArray'](markers=markers)


class MarkerArrayEncoder:
    """``encode(est)`` -> CDR bytes of the MarkerArray of ``est``'s boxes (:func:`marker_array_message`'s)."""

    def __init__(self, frame_id: str, box_color_scale_m: float) -> None:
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
    def _message(self, est: FrameEstimates) -> Any:
        return marker_array_message(est.stamp_ns, self.frame_id, est.ids, *box_arrays(est, self.scale_m))

    def _template(self, n: int) -> bytes:
        """The serialised array of ``n`` boxes holding the sentinel id, position, scale and stamp."""
        rgba = np.tile([1.0, 0.0, 0.0, 0.6], (n, 1))
        msg = marker_array_message(_SEC * 1_000_000_000 + _NSEC, self.frame_id, np.full(n, _ID),
                                   np.tile(_POS, (n, 1)), np.tile(_SCALE, (n, 1)), rgba)
        return bytes(TYPESTORE.serialize_cdr(msg, MSGTYPE))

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
            return bytes(TYPESTORE.serialize_cdr(self._message(est), MSGTYPE))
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
