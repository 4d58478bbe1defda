"""Image decoding, approximate-time pairing and the shipped bags read as paired frames."""
from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from wavy_triangulation.frames.image_decode import ImageDecodeError, decode_image
from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.frames.pairing import ApproximateTimePairer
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
    p = ApproximateTimePairer(2, slop_ns=5, jump_ns=1000)
    assert p.add(0, 100, 'a') == []
    assert p.add(1, 103, 'b') == [([100, 103], ['a', 'b'])]
    assert p.add(0, 200, 'c') == []
    assert p.add(1, 230, 'd') == []  # 200 can never be paired: dropped
    assert p.stats.dropped == 1
    assert p.add(0, 231, 'e') == [([231, 230], ['e', 'd'])]
    assert 'no partner' in p.stats.problems[0]
    # a loop back in time: believed once every view is on the new time line, then pairing goes on
    assert p.add(0, -5000, 'f') == [] and p.stats.time_jumps == 0
    assert p.add(1, -4998, 'g') == [] and p.add(0, -4900, 'h') == []
    assert p.add(1, -4898, 'i') == [([-5000, -4998], ['f', 'g']), ([-4900, -4898], ['h', 'i'])]
    assert p.stats.time_jumps == 1 and 'went back' in p.stats.problems[-1]


MS = 1_000_000


def _stream(n: int, period: int = 33 * MS, delay: int = 3 * MS) -> list[tuple[int, int]]:
    """(view, stamp) of n stereo frames in arrival order."""
    return [(v, k * period + v * delay) for k in range(n) for v in (0, 1)]


def _pair_all(p: ApproximateTimePairer, msgs: list[tuple[int, int]]) -> list[list[int]]:
    return [stamps for v, s in msgs for stamps, _ in p.add(v, s, s)]


def test_pairer_drops_duplicates_without_restarting() -> None:
    p = ApproximateTimePairer(2, slop_ns=10 * MS)
    twice = [m for m in _stream(20) for _ in range(2)]  # a bag with every message written twice
    sets = _pair_all(p, twice)
    assert sets == [[k * 33 * MS, (k * 33 + 3) * MS] for k in range(20)]
    assert p.stats.time_jumps == 0 and p.stats.dropped == 0
    assert p.stats.duplicates == 40
    assert all('duplicate' in line for line in p.take_problems()) and not p.stats.problems


def test_pairer_tolerates_reordering_inside_the_pairing_window() -> None:
    # two publishers on the left topic, stamps 5 ms apart, arriving in either order (a few ms out of
    # order, inside the 10 ms slop); the right camera's one publisher 3 ms after the first
    rng = np.random.default_rng(3)
    msgs = []
    for k in range(30):
        left = [(0, 33 * k * MS), (0, (33 * k + 5) * MS)]
        if rng.random() < 0.5:
            left.reverse()
        msgs += left + [(1, (33 * k + 3) * MS)]
    p = ApproximateTimePairer(2, slop_ns=10 * MS)
    sets = _pair_all(p, msgs)
    assert p.stats.time_jumps == 0
    assert len(sets) == 30 and all(abs(b - a) <= 10 * MS for a, b in sets)  # every right image paired
    assert [b for _, b in sets] == [(33 * k + 3) * MS for k in range(30)]  # in time order
    assert p.stats.strays == 0
    assert p.stats.dropped + p.stats.late == 29  # the surplus left images, counted (the last still queued)


def test_pairer_drops_stray_stamps_and_keeps_pairing() -> None:
    # one image stamped 0, or an hour ahead, once in a while among good ones: dropped, nothing restarts
    base = 1_700_000_000_000_000_000
    msgs = [(v, base + s) for v, s in _stream(40)]
    strays = {10: 0, 30: base + 3_600_000_000_000, 50: 0}
    arriving = []
    for i, m in enumerate(msgs):
        arriving.append(m)
        if i in strays:
            arriving.append((0, strays[i]))
    p = ApproximateTimePairer(2, slop_ns=10 * MS)
    sets = _pair_all(p, arriving)
    assert len(sets) == 40 and p.stats.time_jumps == 0
    assert p.stats.strays == 3
    assert sum('from the other frames' in line for line in p.stats.problems) == 3


def test_pairer_follows_a_genuine_gap_ahead() -> None:
    p = ApproximateTimePairer(2, slop_ns=10 * MS)
    msgs = _stream(5) + [(v, s + 20_000 * MS) for v, s in _stream(5)]
    sets = _pair_all(p, msgs)
    assert len(sets) == 10 and p.stats.gaps == 1 and p.stats.time_jumps == 0 and p.stats.strays == 0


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
