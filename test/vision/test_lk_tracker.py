"""The LK tracker against simulator truth (pool scenario), large jumps, a guess of where the point went,
teleports and bad frames."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from wavy_triangulation.sim.distorted_projection import project_through_surface
from wavy_triangulation.sim.ray_tracer import trace_camera
from wavy_triangulation.sim.renderer import RayCache, RenderSettings, render
from wavy_triangulation.sim.scenario import load_scenario
from wavy_triangulation.vision.lk_tracker import (Reason, TrackerParams, extract_templates, ncc,
                                                 refine_to_templates, sample_patches, track)

N_FRAMES = 9


def _first_hits(cam, sc, pixels: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """3-D point (..., 3) on the nearest target under each pixel and that target's index (-1: none)."""
    rays = trace_camera(cam, pixels, sc.surface, t)
    best = np.full(pixels.shape[:-1], np.inf)
    points = np.full(pixels.shape[:-1] + (3,), np.nan)
    index = np.full(pixels.shape[:-1], -1)
    for k, target in enumerate(sc.scene.targets):
        lam, _, _ = target.hit(rays.origins, rays.directions)
        nearer = (lam < best) & rays.valid
        points[nearer] = rays.origins[nearer] + lam[nearer, None] * rays.directions[nearer]
        best = np.where(nearer, lam, best)
        index[nearer] = k
    return points, index


@pytest.fixture(scope='module')
def pool() -> dict:
    sc = load_scenario('pool')
    cam = sc.cameras[0]
    rng, cache = np.random.default_rng(0), RayCache()
    frames = [render(cam, sc.surface, sc.frame_time(f), sc.scene_at(f), RenderSettings(supersample=1), rng, cache)
              for f in range(N_FRAMES)]
    h, w = frames[0].shape
    grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1).astype(float)
    _, index = _first_hits(cam, sc, grid, sc.frame_time(0))
    # Seed inside each target, away from its silhouette and occlusion edges, where an image
    # corner is a physical point (edge points slide and have no truth).
    mask = np.zeros((h, w), np.uint8)
    for k in range(len(sc.scene.targets)):
        mask |= cv2.erode((index == k).astype(np.uint8), np.ones((25, 25), np.uint8))
    seeds = cv2.goodFeaturesToTrack(frames[0], 300, 0.01, 8, blockSize=7, mask=mask).reshape(-1, 2).astype(float)
    points, _ = _first_hits(cam, sc, seeds, sc.frame_time(0))
    truth = np.stack([project_through_surface(cam, sc.surface, sc.frame_time(f), points)[0] for f in range(N_FRAMES)])
    return {'frames': frames, 'truth': truth}


def test_tracks_match_simulator_truth(pool: dict) -> None:
    frames, truth = pool['frames'], pool['truth']
    assert np.isfinite(truth).all() and len(truth[0]) > 150
    steps = np.linalg.norm(np.diff(truth, axis=0), axis=-1)
    assert np.percentile(steps, 99) > 5  # the waves really move the points
    pts, alive, templates = truth[0], np.ones(len(truth[0]), bool), extract_templates(frames[0], truth[0])
    errors = []
    for f in range(1, N_FRAMES):
        res = track(frames[f - 1], frames[f], pts, TrackerParams(), templates)
        alive &= res.ok
        pts = res.points
        errors.append(np.linalg.norm(pts - truth[f], axis=1)[alive])
    err = np.concatenate(errors)
    assert alive.mean() > 0.85, alive.mean()
    assert np.median(err) < 1.0 and np.percentile(err, 95) < 3.0, np.percentile(err, [50, 95, 100])


def test_large_random_jumps_are_followed(pool: dict) -> None:
    img, pts = pool['frames'][0], pool['truth'][0]
    for dx, dy in ((14.0, -11.0), (-19.5, 6.3), (3.2, 20.0)):
        moved = cv2.warpAffine(img, np.float32([[1, 0, dx], [0, 1, dy]]), img.shape[::-1], flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE)
        res = track(img, moved, pts, TrackerParams(), extract_templates(img, pts))
        err = np.linalg.norm(res.points - (pts + [dx, dy]), axis=1)[res.ok]
        assert res.ok.mean() > 0.9 and np.median(err) < 0.1 and err.max() < 1.0, (dx, dy, res.ok.mean(), err.max())


def _moved(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    return cv2.warpAffine(img, np.float32([[1, 0, dx], [0, 1, dy]]), img.shape[::-1], flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


def _inside(pts: np.ndarray, shape: tuple[int, int], dx: float, dy: float, margin: float = 20.0) -> np.ndarray:
    h, w = shape
    new = pts + [dx, dy]
    return pts[((new >= margin) & (new <= [w - 1 - margin, h - 1 - margin])).all(axis=1)]


@pytest.mark.parametrize('offset', [(30.0, 0.0), (0.0, -30.0), (-21.0, 21.0)])
def test_a_guess_finds_a_jump_lk_alone_does_not(pool: dict, offset: tuple[float, float]) -> None:
    # two pyramid levels reach ~8 px from the start: a 30 px jump is beyond them from the old pixel,
    # a few px from a guess (a static point's prediction)
    img = pool['frames'][0]
    pts = _inside(pool['truth'][0], img.shape, *offset)
    moved, want = _moved(img, *offset), pts + offset
    params = TrackerParams(max_level=1)
    tpl = extract_templates(img, pts)
    alone = track(img, moved, pts, params, tpl)
    found_alone = alone.ok & (np.linalg.norm(alone.points - want, axis=1) < 0.5)
    assert found_alone.mean() < 0.4, found_alone.mean()
    guess = want + np.random.default_rng(4).uniform(-3.0, 3.0, pts.shape)
    res = track(img, moved, pts, params, tpl, guess=guess)
    err = np.linalg.norm(res.points - want, axis=1)
    assert res.ok.all() and np.median(err) < 0.02 and err.max() < 0.1, (res.ok.mean(), err.max())
    assert (np.linalg.norm(res.points - guess, axis=1) < 5.0).all()


def test_the_step_is_measured_from_the_guess(pool: dict) -> None:
    img = pool['frames'][0]
    dx, dy = 30.0, 0.0
    pts = _inside(pool['truth'][0], img.shape, dx, dy)
    moved, want = _moved(img, dx, dy), pts + [dx, dy]
    tpl = extract_templates(img, pts)
    # followed from the old pixel, the 30 px jump is found and refused as a STEP above 20 px ...
    alone = track(img, moved, pts, TrackerParams(max_step_px=20.0), tpl)
    followed = np.linalg.norm(alone.points - want, axis=1) < 0.5
    assert followed.mean() > 0.9 and (alone.reason[followed] == int(Reason.STEP)).all()
    # ... and accepted from a guess 3 px off (the limit of the call: max_step_px)
    near = want + [3.0, 0.0]
    res = track(img, moved, pts, TrackerParams(max_step_px=20.0), tpl, guess=near, max_step_px=4.0)
    assert res.ok.mean() > 0.97 and np.median(np.linalg.norm(res.points - want, axis=1)) < 0.02
    # a guess 15 px from where the point is: LK still gets there, and the jump from the guess is a STEP
    far = want + [0.0, 15.0]
    res = track(img, moved, pts, TrackerParams(), tpl, guess=far, max_step_px=10.0)
    got = np.linalg.norm(res.points - want, axis=1) < 0.5
    assert got.mean() > 0.9 and (res.reason[got] == int(Reason.STEP)).all()
    # without max_step_px the parameter's limit applies (40 px: 15 passes)
    res = track(img, moved, pts, TrackerParams(), tpl, guess=far)
    assert res.ok[got].mean() > 0.97


def test_guess_rows_and_the_fb_limit_of_the_call(pool: dict) -> None:
    frames, truth = pool['frames'], pool['truth']
    pts, tpl = truth[0], extract_templates(frames[0], truth[0])
    plain = track(frames[0], frames[1], pts, TrackerParams(), tpl)
    # NaN guess rows start at their point: the same as no guess
    nan = track(frames[0], frames[1], pts, TrackerParams(), tpl, guess=np.full(pts.shape, np.nan))
    for name in ('points', 'ok', 'fb_error', 'reason'):
        np.testing.assert_array_equal(getattr(nan, name), getattr(plain, name))
    strict = track(frames[0], frames[1], pts, TrackerParams(), tpl, fb_threshold_px=1e-4)
    assert ((strict.reason == int(Reason.FB)) | (strict.fb_error <= 1e-4)).all() and strict.ok.mean() < 0.2
    loose = track(frames[0], frames[1], pts, TrackerParams(fb_threshold_px=1e-4), tpl, fb_threshold_px=3.0)
    np.testing.assert_array_equal(loose.ok, plain.ok)
    with pytest.raises(ValueError, match='guess must have shape'):
        track(frames[0], frames[1], pts, TrackerParams(), tpl, guess=pts[:-1])


@pytest.mark.parametrize('offset', [(15.0, 0.0), (0.0, -15.0), (-15.0, 15.0)])
def test_teleported_track_is_flagged_within_one_call(pool: dict, offset: tuple[float, float]) -> None:
    frames, truth = pool['frames'], pool['truth']
    templates = extract_templates(frames[0], truth[0])
    wrong = truth[0] + offset
    # Only teleports onto *different* texture can be detected by any appearance test.
    different = ncc(templates, extract_templates(frames[0], wrong)) < 0.3
    assert different.sum() > 100
    res = track(frames[0], frames[1], wrong, TrackerParams(), templates)
    assert (~res.ok[different]).mean() > 0.9
    assert set(np.unique(res.reason[different & ~res.ok])) <= {int(Reason.FB), int(Reason.APPEARANCE),
                                                               int(Reason.LOST_FLOW)}


def test_short_backward_pass_agrees_with_the_full_pyramid(pool: dict) -> None:
    # the backward pass from the track's origin on 2 levels vs the full 4-level search from the new pixel
    frames, truth = pool['frames'], pool['truth']
    templates = extract_templates(frames[0], truth[0])
    full = track(frames[0], frames[1], truth[0], TrackerParams(backward_max_level=-1), templates)
    short = track(frames[0], frames[1], truth[0], TrackerParams(), templates)
    np.testing.assert_array_equal(short.points, full.points)  # the forward pass is the same
    assert (short.ok == full.ok).mean() > 0.98
    both = short.ok & full.ok
    assert np.median(np.abs(short.fb_error[both] - full.fb_error[both])) < 0.02


def test_patches_carried_over_give_the_same_result(pool: dict) -> None:
    frames, truth = pool['frames'], pool['truth']
    first = track(frames[0], frames[1], truth[0], TrackerParams())
    keep = first.ok
    again = track(frames[1], frames[2], first.points[keep], TrackerParams(), previous_patches=first.patches[keep])
    fresh = track(frames[1], frames[2], first.points[keep], TrackerParams())
    for name in ('points', 'ok', 'fb_error', 'ncc', 'reason', 'patches'):
        np.testing.assert_array_equal(getattr(again, name), getattr(fresh, name))
    np.testing.assert_allclose(first.patches[keep], sample_patches(frames[1], first.points[keep], 11))
    with pytest.raises(ValueError, match='previous_patches'):
        track(frames[1], frames[2], first.points[keep], TrackerParams(), previous_patches=first.patches)


def test_unrelated_next_image_loses_the_tracks(pool: dict) -> None:
    frames, truth = pool['frames'], pool['truth']
    res = track(frames[0], cv2.flip(frames[5], -1), truth[0], TrackerParams(), extract_templates(frames[0], truth[0]))
    assert (~res.ok).mean() > 0.95


def test_untouched_tracks_pass(pool: dict) -> None:
    img, pts = pool['frames'][0], pool['truth'][0]
    res = track(img, img, pts, TrackerParams(), extract_templates(img, pts))
    assert res.ok.all() and np.abs(res.points - pts).max() < 0.05 and (res.fb_error < 0.05).all()
    assert (res.ncc > 0.99).all() and (res.reason == int(Reason.OK)).all()


@pytest.mark.parametrize('kind', ['black', 'saturated', 'size', 'float', 'colour', 'empty', 'none'])
def test_bad_frames_mark_every_track_lost(pool: dict, kind: str) -> None:
    img, pts = pool['frames'][0], pool['truth'][0][:50]
    bad = {'black': np.zeros_like(img), 'saturated': np.full_like(img, 255), 'size': img[:-10],
           'float': img.astype(np.float32) / 255, 'colour': cv2.cvtColor(img, cv2.COLOR_GRAY2BGR),
           'empty': np.zeros((0, 0), np.uint8), 'none': None}[kind]
    for prev, nxt in ((img, bad), (bad, img)):
        res = track(prev, nxt, pts, TrackerParams())
        assert not res.ok.any() and res.points.shape == (50, 2) and len(res.reason) == 50
        if kind not in ('black', 'saturated'):
            assert (res.reason == int(Reason.BAD_INPUT)).all()


def test_nonfinite_and_border_points_are_lost_not_raised(pool: dict) -> None:
    img = pool['frames'][0]
    pts = np.array([[np.nan, 10.0], [2.0, 2.0], [320.0, 240.0], [1e6, 5.0]])
    res = track(img, img, pts, TrackerParams())
    assert list(res.ok) == [False, False, True, False]
    assert res.reason[0] == Reason.LOST_FLOW and res.reason[1] == Reason.OUT_OF_IMAGE
    assert len(track(img, img, np.zeros((0, 2)), TrackerParams()).ok) == 0
    with pytest.raises(ValueError, match='points'):
        track(img, img, np.zeros((3, 3)), TrackerParams())


def test_patches_match_opencv_subpixel_sampling(pool: dict) -> None:
    img = pool['frames'][0]
    pts = np.random.default_rng(1).uniform([10, 10], [630, 470], (40, 2))
    ref = np.stack([cv2.getRectSubPix(img.astype(np.float32), (11, 11), (float(x), float(y))) for x, y in pts])
    assert np.abs(sample_patches(img, pts, 11) - ref).max() < 0.01


@pytest.mark.parametrize('field, value', [('win_size', 20), ('patch_size', 1), ('max_level', -1), ('epsilon', 0.0),
                                          ('fb_threshold_px', float('nan')), ('min_ncc', 1.5),
                                          ('max_step_px', -3.0), ('max_iterations', 0),
                                          ('backward_max_level', -2)])
def test_params_are_validated(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        TrackerParams(**{field: value})


def test_templates_are_refreshed_only_when_due() -> None:
    from wavy_triangulation.vision.lk_tracker import refresh_templates

    rng = np.random.default_rng(3)
    img = rng.integers(0, 255, (60, 80), dtype=np.uint8)
    pts = np.array([[20.0, 20.0], [40.0, 30.0], [60.0, 40.0], [np.nan, 10.0]])
    old = np.zeros((4, 11, 11), np.float32)
    new = refresh_templates(old, img, pts, np.array([10, 9, 20, 10]), 10)
    assert np.array_equal(new[0], extract_templates(img, pts[:1])[0]) and np.array_equal(new[2], extract_templates(
        img, pts[2:3])[0])
    assert not new[1].any() and not new[3].any() and not old.any()  # not due, lost; the input is untouched
    assert refresh_templates(old, img, pts, np.array([10, 10, 10, 10]), 0) is old


def test_aligning_to_the_birth_template_keeps_tracks_on_their_point(pool: dict) -> None:
    # LK from the last frame adds its errors up frame after frame; aligned to the birth template every
    # frame (refine_to_templates) the track stays on the point the template was taken on
    frames, truth = pool['frames'], pool['truth']
    templates = extract_templates(frames[0], truth[0])
    chained, anchored = truth[0].copy(), truth[0].copy()
    alive = np.ones(len(truth[0]), bool)
    for f in range(1, N_FRAMES):
        a = track(frames[f - 1], frames[f], chained, TrackerParams(win_size=11, max_level=4))
        b = track(frames[f - 1], frames[f], anchored, TrackerParams(win_size=11, max_level=4))
        anchored, ok, sim = refine_to_templates(frames[f], b.points, templates)
        alive &= a.ok & b.ok & ok
        chained = a.points
    e_chain = np.linalg.norm(chained - truth[-1], axis=1)[alive]
    e_anchor = np.linalg.norm(anchored - truth[-1], axis=1)[alive]
    assert alive.mean() > 0.8, alive.mean()
    # (9 calm frames: 0.16 vs 0.20 px; the long warped sequence of test_template_alignment shows the drift)
    assert np.median(e_anchor) < 0.9 * np.median(e_chain), (np.median(e_anchor), np.median(e_chain))
    assert np.median(e_anchor) < 0.25, np.median(e_anchor)


def test_no_templates_give_an_empty_alignment_operator() -> None:
    """A frame whose matcher found nothing adds no track: the operator of no templates is empty, not an error."""
    from wavy_triangulation.vision.lk_tracker import AlignmentOperator
    op = AlignmentOperator.of(np.zeros((0, 11, 11), np.float32))
    assert op.standardised.shape == (0, 121) and op.steps.shape == (0, 2, 121) and op.textured.shape == (0,)
