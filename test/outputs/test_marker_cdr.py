"""The numpy MarkerArray encoder gives the typestore serialiser's bytes exactly."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.outputs.layout import box_arrays
from wavy_triangulation.outputs.marker_cdr import MSGTYPE, MarkerArrayEncoder, marker_array_message
from wavy_triangulation.outputs.typestore import TYPESTORE
from wavy_triangulation.pipeline import FrameEstimates


def _estimates(n: int, seed: int = 0) -> FrameEstimates:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 2, (n, 3))
    half = rng.uniform(0.001, 0.3, (n, 3))
    return FrameEstimates.from_arrays(1_700_000_001_234_567_891, rng.choice(10_000, n, replace=False), pts,
                                      pts - half, pts + half, np.zeros((n, 3, 3)), rng.integers(1, 50, n))


@pytest.mark.parametrize('frame_id', ['rig', 'world', 'left_camera_optical_frame', 'a', 'rig12'])
@pytest.mark.parametrize('n', [0, 1, 7, 200])
def test_bytes_equal_the_typestore_serialiser(frame_id: str, n: int) -> None:
    est = _estimates(n, seed=n)
    message = marker_array_message(est.stamp_ns, frame_id, est.ids, *box_arrays(est, 0.2))
    expected = bytes(TYPESTORE.serialize_cdr(message, MSGTYPE))
    assert MarkerArrayEncoder(frame_id, 0.2).encode(est) == expected


def test_encoded_bytes_decode_back() -> None:
    est = _estimates(5)
    msg = TYPESTORE.deserialize_cdr(MarkerArrayEncoder('rig', 0.2).encode(est), MSGTYPE)
    assert len(msg.markers) == 6 and msg.markers[0].action == 3  # DELETEALL first
    m = msg.markers[3]
    assert m.id == est.ids[2] and m.header.stamp.nanosec == est.stamp_ns % 1_000_000_000
    assert np.allclose([m.scale.x, m.scale.y, m.scale.z], est.box_max[2] - est.box_min[2])
