"""The full birth pipeline on ray-traced renders of the ``pool`` scenario, scored by exact-tracer truth.

A match is correct when the two pixels image the same target point within 2 cm:
each pixel's ray is traced through the wavy surface at the frame's time
(``ray_tracer.trace_camera``) into the scene's targets (``PlanarTarget.hit``,
nearest hit). A pixel whose own ray misses every target (a blob centred just off
a target's edge) takes the first hit among its 4-neighbours 1 px away, else has
no truth point and counts as wrong.
"""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.sim.ray_tracer import trace_camera
from wavy_triangulation.sim.renderer import RayCache, RenderSettings, render
from wavy_triangulation.sim.scenario import Scenario, load_scenario
from wavy_triangulation.vision.bounded_distortion import BoundedDistortionParams
from wavy_triangulation.vision.feature_matching import sift_ratio_matches
from wavy_triangulation.vision.stereo_matcher import StereoMatcher, StereoMatcherParams, StereoMatches

# pool waves: sigma ~ 2.8 px (x) / 2.1 px (y) per view (bags/README.md, bench/wave_statistics.py)
COV = np.array([np.diag([2.8 ** 2, 2.1 ** 2])] * 2)
PARAMS = StereoMatcherParams(min_height=0.5, max_height=5.0,
                             consistency=BoundedDistortionParams(correlation_length_px=60.0))
_OFFSETS = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


@pytest.fixture(scope='module')
def pool() -> Scenario:
    return load_scenario('pool')


@pytest.fixture(scope='module')
def renders(pool: Scenario) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for frame in (0, 20):
        t, scene = pool.frame_time(frame), pool.scene_at(frame)
        out[frame] = tuple(render(cam, pool.surface, t, scene, RenderSettings(supersample=1),
                                  np.random.default_rng(100 * frame + i), RayCache())
                           for i, cam in enumerate(pool.cameras))
    return out


def _truth_points(pool: Scenario, frame: int, view: int, pixels: np.ndarray) -> np.ndarray:
    px = pixels[:, None, :] + _OFFSETS[None]
    rays = trace_camera(pool.cameras[view], px, pool.surface, pool.frame_time(frame))
    best = np.full(px.shape[:2], np.inf)
    for target in pool.scene_at(frame).targets:
        lam, _, _ = target.hit(rays.origins, rays.directions)
        best = np.minimum(best, np.where(rays.valid, lam, np.inf))
    pts = rays.origins + np.where(np.isfinite(best), best, np.nan)[..., None] * rays.directions
    return pts[np.arange(len(pixels)), np.argmax(np.isfinite(best), axis=1)]


def _correct(pool: Scenario, frame: int, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    err = np.linalg.norm(_truth_points(pool, frame, 0, left) - _truth_points(pool, frame, 1, right), axis=1)
    return err < 0.02  # NaN (no truth) compares False


@pytest.mark.parametrize('frame', [0, 20])
def test_matches_are_correct_and_beat_the_sift_baseline(pool: Scenario, renders: dict, frame: int) -> None:
    left, right = renders[frame]
    res = StereoMatcher(pool.cameras, COV, PARAMS).match(left, right)
    base = sift_ratio_matches(left, right)
    ok = _correct(pool, frame, res.left, res.right)
    ok_base = _correct(pool, frame, base.left, base.right)
    report = (f'frame {frame}: matcher {ok.mean():.4f} of {len(res)} correct (counts {res.counts}); '
              f'SIFT+ratio baseline {ok_base.mean():.4f} of {len(base)}')
    assert len(res) >= 50, report
    assert ok.mean() >= 0.98, report
    assert ok_base.mean() <= ok.mean(), report
    c = res.counts
    assert c['raw'] >= c['ratio_mutual'] >= c['gate'] >= c['consistency'] == len(res), report
    assert res.points.shape == (len(res), 3) and np.all((res.points[:, 2] > 0.5) & (res.points[:, 2] < 5.0))
    # the ML points sit on the targets (1.45 and 1.8 m up) to within the stereo uncertainty
    assert np.median(np.min(np.abs(res.points[:, 2:3] - [1.45, 1.8]), axis=1)) < 0.05


def test_masks_restrict_births(pool: Scenario, renders: dict) -> None:
    left, right = renders[0]
    mask = np.zeros_like(left)
    mask[:, :320] = 255
    res = StereoMatcher(pool.cameras, COV, PARAMS).match(left, right, left_mask=mask)
    assert len(res) > 0 and res.left[:, 0].max() < 321


def test_bad_inputs_give_empty_results(pool: Scenario, renders: dict) -> None:
    left, right = renders[0]
    matcher = StereoMatcher(pool.cameras, COV, PARAMS)
    black = np.zeros_like(left)
    cases = [(black, black), (left.astype(np.float32), right), (np.zeros((0, 0), np.uint8), right),
             (left[:240], right[:240]), (left, right[:, :600]), (left[..., None], right), (None, right),
             (left, np.full_like(right, 128))]
    for a, b in cases:
        res = matcher.match(a, b)
        assert isinstance(res, StereoMatches) and len(res) == 0
        assert res.left.shape == (0, 2) and res.points.shape == (0, 3)
    assert len(matcher.match(left, right, left_mask=np.ones((3, 3), np.uint8))) == 0


def test_bad_configuration_raises(pool: Scenario) -> None:
    with pytest.raises(ValueError, match='cameras'):
        StereoMatcher(pool.cameras[:1], COV)
    with pytest.raises(ValueError, match='covariances'):
        StereoMatcher(pool.cameras, np.eye(2))
    with pytest.raises(ValueError, match='max_height'):
        StereoMatcher(pool.cameras, COV, StereoMatcherParams(min_height=2.0, max_height=1.0))


def test_a_right_camera_of_half_the_resolution_still_matches(pool: Scenario, renders: dict) -> None:
    # a rig whose cameras differ in resolution (consistent CameraInfo): matched at a common scale
    import dataclasses
    left_cam, right_cam = pool.cameras
    lens = right_cam.lens
    K = lens.K.copy()
    K[:2] *= 0.5
    K[:2, 2] = (lens.K[:2, 2] + 0.5) * 0.5 - 0.5  # pixel centres at integers in both grids
    half = dataclasses.replace(right_cam, lens=dataclasses.replace(lens, K=K, width=lens.width // 2,
                                                                    height=lens.height // 2))
    left = renders[0][0]
    right = render(half, pool.surface, pool.frame_time(0), pool.scene_at(0), RenderSettings(supersample=1),
                   np.random.default_rng(1), RayCache())
    res = StereoMatcher([left_cam, half], COV, PARAMS).match(left, right)
    assert len(res) >= 30
    rays = trace_camera(half, res.right[:, None, :] + _OFFSETS[None], pool.surface, pool.frame_time(0))
    assert rays.valid.any()
    pts_l = _truth_points(pool, 0, 0, res.left)
    # the right pixels' truth through the half-resolution camera
    best = np.full(rays.valid.shape, np.inf)
    for target in pool.scene_at(0).targets:
        lam, _, _ = target.hit(rays.origins, rays.directions)
        best = np.minimum(best, np.where(rays.valid, lam, np.inf))
    pts_r = rays.origins + np.where(np.isfinite(best), best, np.nan)[..., None] * rays.directions
    pts_r = pts_r[np.arange(len(res)), np.argmax(np.isfinite(best), axis=1)]
    correct = np.linalg.norm(pts_l - pts_r, axis=1) < 0.03
    assert correct.mean() >= 0.95
