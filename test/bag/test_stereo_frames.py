"""Image decoding, approximate-time pairing and the shipped bags read as paired frames."""
from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from wavy_triangulation.bag.image_decode import ImageDecodeError, decode_image
from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.pairing import ApproximateTimePairer
from wavy_triangulation.rig import load_rig

REPO = Path(__file__).resolve().parents[2]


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


def test_pairer_pairs_within_slop_drops_orphans_and_restarts_on_time_jumps() -> None:
    p = ApproximateTimePairer(2, slop_ns=5)
    assert p.add(0, 100, 'a') == []
    assert p.add(1, 103, 'b') == [([100, 103], ['a', 'b'])]
    assert p.add(0, 200, 'c') == []
    assert p.add(1, 230, 'd') == []  # 200 can never be paired: dropped
    assert p.stats.dropped == 1
    assert p.add(0, 231, 'e') == [([231, 230], ['e', 'd'])]
    assert 'no partner' in p.stats.problems[0]
    assert p.add(0, 50, 'f') == [] and p.stats.time_jumps == 1 and 'backwards' in p.stats.problems[-1]
    assert p.add(1, 52, 'g') == [([50, 52], ['f', 'g'])]


def test_shipped_pool_bag_reads_as_paired_frames_matching_its_sidecar() -> None:
    rig = load_rig(REPO / 'config' / 'pool_rig.yaml')
    frames = list(stereo_frames(REPO / 'bags' / 'pool', rig))
    truth = json.loads((REPO / 'bags' / 'pool' / 'ground_truth.json').read_text())
    assert len(frames) == truth['frames']
    f = frames[0]
    assert set(f.lenses) == {'left', 'right'}  # the right CameraInfo is logged just after the right image
    assert not f.problems and all(im is not None and im.shape == (480, 640) for im in f.images)
    assert f.stamps_ns[1] - f.stamps_ns[0] == truth['right_delay_ns']
    assert np.allclose(f.lenses['left'].K, truth['cameras'][0]['K'])
    assert f.surface_height == pytest.approx(truth['mean_water_level'], abs=1e-3)
